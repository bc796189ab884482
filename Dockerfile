# feetslam service: API + one embedded worker on SQLite in the /data volume.
#   docker build -t feetslam .
#   docker run -p 8000:8000 -v feetslam-data:/data feetslam
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    FEETSLAM_DATABASE_URL=sqlite:////data/feetslam.db \
    FEETSLAM_HOST=0.0.0.0 \
    FEETSLAM_PORT=8000 \
    NUMBA_CACHE_DIR=/tmp/numba-cache

RUN groupadd --system --gid 10001 feetslam \
    && useradd --system --uid 10001 --gid feetslam --home-dir /app --shell /usr/sbin/nologin feetslam

WORKDIR /app
# Editable install, so that the package finds alembic.ini and migrations/ beside it in /app.
COPY pyproject.toml README.md alembic.ini ./
COPY migrations ./migrations
COPY app ./app
RUN pip install -e . \
    && mkdir -p /data \
    && chown feetslam:feetslam /data

USER feetslam
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status == 200 else 1)"]

CMD ["feetslam", "serve"]
