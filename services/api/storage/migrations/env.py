"""Alembic's environment: always online, on the connection (and inside the transaction) the gateway opened.

``storage.migrate`` passes that connection in ``config.attributes``; there is no alembic.ini, no
URL of its own and no offline mode, so the revisions run only the way the gateway runs them.
"""

from alembic import context

connection = context.config.attributes["connection"]
context.configure(connection=connection, target_metadata=None)
with context.begin_transaction():  # the gateway's transaction already: Alembic adds none of its own
    context.run_migrations()
