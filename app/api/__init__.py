"""The HTTP layer: routers under /v1, pydantic schemas, problem+json errors and the upload size limit."""
