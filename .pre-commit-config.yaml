# pre-commit hooks: the same lint and format checks .ci/run enforces (`pip install pre-commit`,
# then `pre-commit install` once per clone). `rev` is the ruff release this tree was last checked
# with (ruff 0.17.7); bump it when the `test` extra resolves a newer ruff.
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7
    hooks:
      - id: ruff-check
      - id: ruff-format
