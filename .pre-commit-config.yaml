# pre-commit install  (hooks run the project's own ruff and mypy from .venv: no downloads)
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy (app/engine, app/services)
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        types: [python]
      - id: import-linter
        name: import-linter (layers)
        entry: .venv/bin/lint-imports
        language: system
        pass_filenames: false
        types: [python]
