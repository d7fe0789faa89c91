"""Alembic's migrations of the registry (env.py and versions/), run by ``storage.migrate`` at gateway start."""
