"""The HTTP API through TestClient and what it stands on: access, use cases, the database and migrations."""
