# docker compose -f docker/compose.yaml up --build                    (one API replica, one worker)
# docker compose -f docker/compose.yaml up --build --scale worker=3   (more workers)
# Settings are VFRIEND_* variables (see docs/service.md); put them in a .env file beside this one
# or in the shell's environment. Distributed on Redis (docs/scaling.md): job state, the job queue
# and pose streams in `redis` (append-only file in its own volume: no job is lost when it
# restarts); uploads, models and job outputs in the `vfriend-data` volume every service mounts
# (across machines: an NFS export, a cloud file share or a Kubernetes ReadWriteMany volume).
x-vfriend: &vfriend
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: virtual-friend:latest
  volumes:
    - vfriend-data:/data
  depends_on:
    - redis
  # running jobs are handed back to the queue on shutdown; give them time to close their files
  stop_grace_period: 30s
  restart: unless-stopped

services:
  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redis-data:/data
    restart: unless-stopped

  api:
    <<: *vfriend
    # API only: jobs run on the workers
    command: ["vfriend", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data",
              "--redis", "redis://redis:6379/0", "--workers", "0"]
    ports:
      - "8000:8000"
    environment:
      VFRIEND_API_KEY: ${VFRIEND_API_KEY:-}
      VFRIEND_MAX_UPLOAD_MB: ${VFRIEND_MAX_UPLOAD_MB:-200}
      VFRIEND_MAX_DURATION_S: ${VFRIEND_MAX_DURATION_S:-600}
      VFRIEND_MAX_WIDTH: ${VFRIEND_MAX_WIDTH:-1920}
      VFRIEND_MAX_HEIGHT: ${VFRIEND_MAX_HEIGHT:-1080}

  worker:
    <<: *vfriend
    # the container's host name is its consumer name: a restarted container finishes its own jobs first
    command: ["sh", "-c", "exec vfriend worker --redis redis://redis:6379/0 --data-dir /data --name \"$$(hostname)\""]
    environment:
      VFRIEND_CONCURRENCY: ${VFRIEND_CONCURRENCY:-1}
      VFRIEND_CLAIM_TIMEOUT_S: ${VFRIEND_CLAIM_TIMEOUT_S:-30}
      VFRIEND_MAX_ATTEMPTS: ${VFRIEND_MAX_ATTEMPTS:-3}
    # a worker serves no HTTP: the image's /healthz check does not apply
    healthcheck:
      disable: true

volumes:
  vfriend-data:
  redis-data:
