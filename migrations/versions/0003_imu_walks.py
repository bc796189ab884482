"""walks: status, raw IMU recording and its conversion job (raw IMU uploads, issue 6)

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("walks", schema=None) as batch_op:
        batch_op.add_column(sa.Column("status", sa.String(length=20), server_default="ready", nullable=False))
        batch_op.add_column(sa.Column("imu_csv", sa.Text(), nullable=True))
        batch_op.add_column(sa.Column("job_id", sa.Integer(), nullable=True))


def downgrade() -> None:
    # Walks whose steps were never made cannot exist without these columns.
    op.execute("DELETE FROM walks WHERE status != 'ready'")
    with op.batch_alter_table("walks", schema=None) as batch_op:
        batch_op.drop_column("job_id")
        batch_op.drop_column("imu_csv")
        batch_op.drop_column("status")
