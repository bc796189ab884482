"""Persistence: SQLAlchemy 2 models, engine and session factory (SQLite by default, PostgreSQL-ready)."""
