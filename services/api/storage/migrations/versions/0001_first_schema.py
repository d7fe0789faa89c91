"""The first registry schema (user_version 1 of the hand-written migrations): policies, tags, aliases, runs.

Revision ID: 0001
Revises:
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None
KEYED = {"sqlite_with_rowid": False}


def upgrade() -> None:
    op.create_table(
        "policies",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("scenario", sa.Text, nullable=False),
        sa.Column("robot", sa.Text, nullable=False),
        sa.Column("version", sa.Integer, nullable=False),
        sa.Column("checksum", sa.Text, nullable=False, unique=True),
        sa.Column("run_id", sa.Text, nullable=False),
        sa.Column("created_at", sa.Text, nullable=False),
        sa.Column("body", sa.LargeBinary, nullable=False),
        sa.UniqueConstraint("scenario", "robot", "version"),
    )
    op.create_index("policies_by_scenario", "policies", ["scenario", "id"])
    op.create_table(
        "policy_robots",
        sa.Column("robot", sa.Text, nullable=False),
        sa.Column("policy_id", sa.Integer, sa.ForeignKey("policies.id"), nullable=False),
        sa.PrimaryKeyConstraint("robot", "policy_id"),
        **KEYED,
    )
    op.create_table(
        "tags",
        sa.Column("policy_id", sa.Integer, sa.ForeignKey("policies.id"), nullable=False),
        sa.Column("tag", sa.Text, nullable=False),
        sa.PrimaryKeyConstraint("policy_id", "tag"),
        **KEYED,
    )
    op.create_index("tags_by_tag", "tags", ["tag"])
    op.create_table(
        "aliases",
        sa.Column("scenario", sa.Text, nullable=False),
        sa.Column("alias", sa.Text, nullable=False),
        sa.Column("policy_id", sa.Integer, sa.ForeignKey("policies.id"), nullable=False),
        sa.Column("updated_at", sa.Text, nullable=False),
        sa.PrimaryKeyConstraint("scenario", "alias"),
        **KEYED,
    )
    op.create_table(
        "runs",
        sa.Column("id", sa.Text, primary_key=True),
        sa.Column("status", sa.Text, nullable=False),
        sa.Column("scenario", sa.Text, nullable=False),
        sa.Column("request", sa.Text, nullable=False),
        sa.Column("iteration", sa.Integer, nullable=False),
        sa.Column("total", sa.Integer, nullable=False),
        sa.Column("policy_id", sa.Integer, sa.ForeignKey("policies.id")),
        sa.Column("error", sa.Text),
        sa.Column("created_at", sa.Text, nullable=False),
        sa.Column("started_at", sa.Text),
        sa.Column("finished_at", sa.Text),
    )


def downgrade() -> None:
    for table in ("runs", "aliases", "tags", "policy_robots", "policies"):
        op.drop_table(table)
