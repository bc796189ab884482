"""The FastAPI application: routers under /v1, problem+json errors, upload limit, stable OpenAPI.

``create_app()`` is the factory (uvicorn ``--factory app.main:create_app``); it does not migrate the
database, ``feetslam migrate`` / ``feetslam serve`` do. Every route but ``/healthz``, the
documentation, ``/login`` and the pages' static files needs an access key (app/api/auth.py); the
routers of app/web (the browser pages and the map render endpoints) get a reader check and a site
check of the ids in their paths (``auth.page_access``).
"""

from __future__ import annotations

from fastapi import Depends, FastAPI
from fastapi.openapi.utils import get_openapi
from sqlalchemy.orm import Session, sessionmaker
from uvicorn.middleware.proxy_headers import ProxyHeadersMiddleware

from app import __version__
from app.api import auth, docs, health, jobs, keys, maps, problems, sites, slow_clients, walks
from app.api.problems import Problem
from app.api.schemas import MapFile
from app.config import Settings, get_settings
from app.db.session import engine_for, make_session_factory
from app.engine.imu.params import ZuptParams
from app.engine.params import adapter as params_adapter
from app.services import cpu
from app.services.maps import MapCache
from app.web import pages, render

API_VERSION = __version__  #: the OpenAPI document's version is the package version
#: Operations answered without an access key (the session endpoints check the key they are given).
_KEYLESS_PATHS = frozenset({"/healthz", "/v1/session"}) | auth.PUBLIC_PATHS


def create_app(
    settings: Settings | None = None, session_factory: sessionmaker[Session] | None = None
) -> FastAPI:
    """Build the app for ``settings`` (default: from the environment) and its database."""
    settings = settings or get_settings()
    app = FastAPI(
        title="feetslam",
        version=API_VERSION,
        description="FootSLAM maps of human motion, their map entropy metrics and Turbo FeetSLAM.",
        docs_url=None,
        redoc_url=None,
    )
    if session_factory is None:
        session_factory = make_session_factory(engine_for(settings))
    app.state.settings = settings
    cpu.configure(settings.cpu_processes, settings.cpu_nice)
    app.state.session_factory = session_factory
    app.state.map_cache = MapCache(settings.figures_cache_size)
    app.state.key_cache = auth.KeyCache(settings.key_cache_s)
    problems.install(app)
    docs.install(app)
    auth.install(app)
    for router in (health.router, sites.router, walks.router, maps.router, jobs.router, keys.router):
        app.include_router(router)
    app.include_router(keys.session_router)
    for router in (pages.router, render.router):
        app.include_router(router, dependencies=[Depends(auth.page_access)])
    app.add_middleware(problems.JsonDepthLimit)  # inside the size limit: only bounded bodies are buffered
    app.add_middleware(problems.BodySizeLimit, max_bytes=settings.max_upload_bytes)
    app.add_middleware(
        slow_clients.BodyTimeout,
        body_timeout_s=settings.body_timeout_s,
        body_deadline_s=settings.body_deadline_s,
    )
    # X-Forwarded-Proto from a trusted proxy makes the scheme https (the key cookie is then Secure);
    # here rather than in uvicorn, so the app behaves alike under any server and in the tests
    app.add_middleware(ProxyHeadersMiddleware, trusted_hosts=settings.forwarded_allow_ips)
    app.openapi = lambda: openapi_document(app)
    return app


def openapi_document(app: FastAPI) -> dict:
    """The OpenAPI document with problem+json for every error and the map file schema."""
    if app.openapi_schema:
        return app.openapi_schema
    doc = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    for model in (Problem, MapFile):
        js = model.model_json_schema(ref_template="#/components/schemas/{model}")
        schemas.update(js.pop("$defs", {}))
        schemas[model.__name__] = js
    # the ZUPT parameters of an IMU upload (form field imu_params, a JSON text)
    zupt_schema = params_adapter(ZuptParams).json_schema(ref_template="#/components/schemas/{model}")
    schemas["ZuptParams"] = zupt_schema
    ref = {"$ref": "#/components/schemas/Problem"}
    doc["components"]["securitySchemes"] = {
        "accessKey": {
            "type": "http",
            "scheme": "bearer",
            "bearerFormat": "fs_<id>_<secret>",
            "description": "an access key (feetslam keys create); the pages send it as cookie feetslam_key",
        }
    }
    for path, path_item in doc.get("paths", {}).items():
        for op in path_item.values():
            if path not in _KEYLESS_PATHS:
                op["security"] = [{"accessKey": []}]
                op["responses"].setdefault("401", {"description": "No valid access key"})
                op["responses"].setdefault("403", {"description": "The key's role is too low"})
            for code, resp in op.get("responses", {}).items():
                if code[0] in "45":
                    resp["content"] = {"application/problem+json": {"schema": ref}}
    for name in ("HTTPValidationError", "ValidationError"):
        schemas.pop(name, None)
    app.openapi_schema = doc
    return doc
