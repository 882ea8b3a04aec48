"""Session hooks: tell tests/clients.py which client workflows this session runs, so that it
flies only those side by side."""


def pytest_collection_modifyitems(session, config, items):
    import clients

    clients.select(item.originalname or item.name for item in items)
