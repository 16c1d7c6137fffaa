# The grading service, headless: Debian Python + Mesa's EGL/llvmpipe (a GPU driver is used where present).
# Same steps as the README: scripts/setup installs, then the main job (`grader serve`) runs.
#   docker build -t shader-grader . && docker run -p 8000:8000 -v grader-data:/app/data shader-grader
# Settings: GRADER_* environment variables (docs/service.md); the generated instructor token is in
# /app/data/instructor_token (or pass -e GRADER_INSTRUCTOR_TOKEN=...).
FROM python:3.11-slim-bookworm
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY . /app
RUN ./scripts/setup --runtime
# The render cache, filled at build time: every reference and mistake-variant image of the built-in assignments,
# so the first submissions after a start compile no reference program (README "Render cache"). Outside the
# data volume, so that it always matches this image's grader and driver; set GRADER_CACHE_DIR to move it.
ENV GRADER_CACHE_DIR=/app/render-cache
RUN .venv/bin/grader warm --all
VOLUME /app/data
EXPOSE 8000
CMD [".venv/bin/grader", "serve", "--host", "0.0.0.0", "--port", "8000"]
