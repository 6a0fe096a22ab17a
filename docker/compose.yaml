# docker compose -f docker/compose.yaml up --build
# Settings are VFRIEND_* variables (see docs/service.md); put them in a .env file beside this one
# or in the shell's environment. The data volume keeps jobs and models across restarts.
services:
  vfriend:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: virtual-friend:latest
    ports:
      - "8000:8000"
    environment:
      VFRIEND_API_KEY: ${VFRIEND_API_KEY:-}
      VFRIEND_CONCURRENCY: ${VFRIEND_CONCURRENCY:-1}
      VFRIEND_MAX_UPLOAD_MB: ${VFRIEND_MAX_UPLOAD_MB:-200}
      VFRIEND_MAX_DURATION_S: ${VFRIEND_MAX_DURATION_S:-600}
      VFRIEND_MAX_WIDTH: ${VFRIEND_MAX_WIDTH:-1920}
      VFRIEND_MAX_HEIGHT: ${VFRIEND_MAX_HEIGHT:-1080}
    volumes:
      - vfriend-data:/data
    # running jobs are stopped and marked interrupted on shutdown; give them time to close their files
    stop_grace_period: 30s
    restart: unless-stopped

volumes:
  vfriend-data:
