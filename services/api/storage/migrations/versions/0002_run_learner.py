"""Each run records the learner that took it (user_version 2 of the hand-written migrations).

Revision ID: 0002
Revises: 0001
"""

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("runs", sa.Column("learner", sa.Text))


def downgrade() -> None:
    op.drop_column("runs", "learner")
