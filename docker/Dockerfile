# Virtual Friend service: `vfriend serve` on port 8000, state in the /data volume.
#
#   docker compose -f docker/compose.yaml up --build      (or, from the repository root:)
#   docker build -f docker/Dockerfile -t virtual-friend . && docker run -p 8000:8000 -v vfriend-data:/data virtual-friend
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VFRIEND_DATA_DIR=/data

WORKDIR /app

# The install step is the README's: `pip install .` (numpy, scipy, OpenCV headless with its own
# FFmpeg, FastAPI, uvicorn, msgpack all come as wheels: no system packages are needed).
COPY pyproject.toml README.md ./
COPY pipeline ./pipeline
COPY service ./service
RUN pip install .

# Run as an unprivileged user; the database, models, uploads and job outputs live in /data.
RUN useradd --create-home --uid 10001 vfriend \
    && mkdir -p /data \
    && chown vfriend:vfriend /data
USER vfriend
VOLUME ["/data"]

EXPOSE 8000

# Slim images have no curl: ask /healthz with Python's standard library.
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status == 200 else 1)"]

CMD ["vfriend", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]
