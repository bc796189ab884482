"""ids never reused on SQLite: AUTOINCREMENT on every integer primary key

SQLite gives a new row the largest id + 1, so the id of the last-deleted row came back and an old job's
``walk_id`` could name an unrelated walk. AUTOINCREMENT keeps the highest id ever used in
``sqlite_sequence``. PostgreSQL's sequences never reuse ids: nothing to do there.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-17
"""

from __future__ import annotations

from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

#: parents before children; each is rebuilt (SQLite cannot add AUTOINCREMENT in place)
_TABLES = ("sites", "walks", "jobs", "maps", "job_artifacts")


def _rebuild(autoincrement: bool) -> None:
    if op.get_bind().dialect.name != "sqlite":
        return
    for table in _TABLES:
        with op.batch_alter_table(
            table, recreate="always", table_kwargs={"sqlite_autoincrement": autoincrement}
        ):
            pass


def upgrade() -> None:
    _rebuild(True)


def downgrade() -> None:
    _rebuild(False)
