"""Use cases of the service: each function takes a SQLAlchemy session explicitly and never commits
on behalf of its caller unless its docstring says so. The API layer maps their errors to problem+json."""
