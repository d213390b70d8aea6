"""The tests' shared fixtures; the helpers that are not fixtures are in ``fmu_host.py``."""

import os
import sys

sys.path.insert(0, os.path.dirname(__file__))

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """Crane.fmu, Wind.fmu and CraneWind.ssp built fresh by build_fmus.py for this session."""
    import fmu_host

    paths = fmu_host.build_fmus(tmp_path_factory.mktemp("fmus"))
    yield paths
    fmu_host.cleanup()


@pytest.fixture(scope="session")
def fmus3(fmus, tmp_path_factory):
    """The FMI 3.0 Crane.fmu, Wind.fmu, CraneWind.fmu and their SSPs, made once per session
    from the session's FMI 2.0 build (``fmu_host.build_fmus3``)."""
    import fmu_host

    return fmu_host.build_fmus3(fmus, tmp_path_factory.mktemp("fmus3"))


@pytest.fixture(scope="session")
def ssp(fmus):
    """The session's CraneWind.ssp, as a command-line word."""
    return str(fmus["SSP"])


@pytest.fixture(scope="module")
def unzipped(fmus, tmp_path_factory):
    """Each FMU extracted once per test module: ``{name: Unzipped(dir, md)}``."""
    import fmu_host

    base = tmp_path_factory.mktemp("unzipped")
    return {name: fmu_host.unzip(fmus[name], base / name) for name in ("Crane", "Wind")}


@pytest.fixture(scope="session")
def bare_c_host(tmp_path_factory):
    """The compiled C host and the (empty) environment it runs in, for FMUs that carry their
    own Python runtime (``.exe``, ``.env``)."""
    from types import SimpleNamespace

    import fmu_host

    exe = fmu_host.compile_c_host(tmp_path_factory.mktemp("c_host"))
    return SimpleNamespace(exe=exe, env=dict(fmu_host.C_ENV))


@pytest.fixture(scope="session")
def c_host(bare_c_host):
    """:func:`bare_c_host`, skipping where this Python has no shared libpython (an FMU built
    here could not load it in a C host)."""
    import sysconfig

    libdir, ldlib = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LDLIBRARY")
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        pytest.skip(f"no shared libpython to run the FMUs in a C host (LIBDIR/LDLIBRARY = "
                    f"{libdir}/{ldlib})")
    return bare_c_host
