# pre-commit install   (then every commit runs ruff with the configuration in pyproject.toml)
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7            # the ruff of the development venv; pyproject asks ruff>=0.6
    hooks:
      - id: ruff
