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
