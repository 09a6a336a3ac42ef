# pre-commit hooks: the same tools and versions as `make lint` (the project's .venv and Debian's clang-format),
# so a commit is checked as CI checks it. Install once: `.venv/bin/pip install pre-commit && .venv/bin/pre-commit install`.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check --fix
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format
        language: system
        types: [python]
      - id: mypy
        name: mypy --strict
        entry: .venv/bin/mypy controller export hil evaluation training sim_stub pqlf
        language: system
        types: [python]
        pass_filenames: false
      - id: clang-format
        name: clang-format (the hand-written C)
        entry: clang-format -i
        language: system
        files: ^export/c/(src|harness)/.*\.[ch]$
