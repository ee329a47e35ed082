"""`python -m ingest INPUT... --out DIR/NAME` (from server/, or with server/ on PYTHONPATH)."""
from .cli import main

if __name__ == "__main__":
    raise SystemExit(main())
