"""The mean theta each run's learner reported as it trained (user_version 3 of the hand-written migrations).

Revision ID: 0003
Revises: 0002
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "run_theta",
        sa.Column("run_id", sa.Text, sa.ForeignKey("runs.id"), nullable=False),
        sa.Column("iteration", sa.Integer, nullable=False),
        sa.Column("theta1", sa.Double, nullable=False),
        sa.Column("theta2", sa.Double, nullable=False),
        sa.Column("theta3", sa.Double, nullable=False),
        sa.PrimaryKeyConstraint("run_id", "iteration"),
        sqlite_with_rowid=False,
    )


def downgrade() -> None:
    op.drop_table("run_theta")
