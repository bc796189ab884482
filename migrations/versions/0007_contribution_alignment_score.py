"""site map contributions: each one's alignment score, whose median over the merged ones sets the
limit of the next join (app.engine.merge.score_limit_bits)

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-25
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("site_map_contributions", schema=None) as batch_op:
        batch_op.add_column(sa.Column("alignment_bits_per_hex", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("site_map_contributions", schema=None) as batch_op:
        batch_op.drop_column("alignment_bits_per_hex")
