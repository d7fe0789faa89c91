"""Scale-out: run order across gateways, why a run waits, a 4th theta, checkpoints and robot leases.

Revision ID: 0004
Revises: 0003
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("runs", sa.Column("queued_reason", sa.Text))
    op.add_column("runs", sa.Column("seq", sa.Integer))
    # the runs stored so far keep their order: SQLite's rowid is the order they were inserted in
    order = "rowid" if op.get_bind().dialect.name == "sqlite" else "created_at, id"
    op.execute(f"UPDATE runs SET seq = (SELECT n FROM (SELECT id, ROW_NUMBER() OVER (ORDER BY {order}) AS n "
               "FROM runs) numbered WHERE numbered.id = runs.id)")
    op.create_index("runs_by_seq", "runs", ["seq"], unique=True)
    op.add_column("run_theta", sa.Column("theta4", sa.Double))
    op.create_table(
        "checkpoints",
        sa.Column("run_id", sa.Text, sa.ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True),
        sa.Column("seq", sa.Integer, nullable=False),
        sa.Column("body", sa.LargeBinary, nullable=False),
        sa.Column("updated_at", sa.Text, nullable=False),
    )
    op.create_table(
        "leases",
        sa.Column("robot", sa.Text, primary_key=True),
        sa.Column("run_id", sa.Text, sa.ForeignKey("runs.id", ondelete="CASCADE"), nullable=False),
        sa.Column("acquired_at", sa.Text, nullable=False),
    )
    op.create_index("leases_by_run", "leases", ["run_id"])


def downgrade() -> None:
    op.drop_table("leases")
    op.drop_table("checkpoints")
    op.drop_column("run_theta", "theta4")
    op.drop_index("runs_by_seq", "runs")
    op.drop_column("runs", "seq")
    op.drop_column("runs", "queued_reason")
