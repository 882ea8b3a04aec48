"""Session hooks: the shared support modules importable from every test folder (tests/README.md),
and tell tests/clients.py which client workflows this session runs, so that it flies only those
side by side."""

import sys
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:            # pytest's default import mode puts it there too; any mode works
    sys.path.insert(0, _HERE)


def pytest_collection_modifyitems(session, config, items):
    import clients

    clients.select(item.originalname or item.name for item in items)
