# pre-commit install && pre-commit run -a   (the checks of scripts/check and .ci/run; this one formats in place)
# Local hooks run the ruff and mypy of the dev extra (pip install -e '.[dev]'): the versions pinned in
# pyproject.toml, no hook repositories to fetch.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format
        entry: ruff format --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy (kamlog/, as configured in pyproject.toml)
        entry: mypy
        language: system
        pass_filenames: false
        types: [python]
