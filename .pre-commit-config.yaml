# pre-commit (pip install pre-commit; pre-commit install): the checks of `make lint` on each
# commit. The ruff rev is the ruff of requirements/constraints.txt; change both together.
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7
    hooks:
      - id: ruff-check
      - id: ruff-format
  - repo: local
    hooks:
      # The venv's import-linter (make setup) on the whole package: contracts in .importlinter.
      - id: lint-imports
        name: import contracts (lint-imports)
        entry: .venv/bin/lint-imports
        language: system
        types: [python]
        pass_filenames: false
