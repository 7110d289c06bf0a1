# `pre-commit install` once; then every commit runs the same checks CI runs. The hooks use the ruff
# that `pip install -e ".[dev]"` installed (language: system), so nothing is downloaded at commit time.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: ruff format --check --force-exclude
        language: system
        types: [python]
