# The grading service, headless: Debian Python + Mesa's EGL/llvmpipe (a GPU driver is used where present).
# Same steps as the README: scripts/setup installs, then the main job runs.
FROM python:3.11-slim-bookworm
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY . /app
RUN ./scripts/setup
CMD [".venv/bin/grader", "gallery", "--out", "/app/out"]
