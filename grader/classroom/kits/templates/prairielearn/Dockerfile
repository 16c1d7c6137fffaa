# PrairieLearn external-grader image, made by `grader kit prairielearn` (docs/kits.md).
#   docker build -t {{ image }} .   then push it where PrairieLearn pulls images from (docs/kits.md)
FROM python:3.12-slim-bookworm

# Mesa's EGL driver: headless OpenGL (llvmpipe) without a GPU or a display
RUN apt-get update \
 && apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri \
 && rm -rf /var/lib/apt/lists/*

COPY {{ wheel }} /opt/shader-grader/
RUN python -m venv /opt/shader-grader/venv \
 && /opt/shader-grader/venv/bin/pip install --no-cache-dir /opt/shader-grader/{{ wheel }} \
 && ln -s /opt/shader-grader/venv/bin/grader /usr/local/bin/grader

COPY common.sh /opt/shader-grader/common.sh
COPY kit/ /opt/shader-grader/kit/
COPY grade-shaders /usr/local/bin/grade-shaders
RUN chmod 755 /usr/local/bin/grade-shaders

# the reference renders of the question's assignment, made once here instead of in every grading job
ENV GRADER_CACHE_DIR=/opt/shader-grader/cache
RUN cd /opt/shader-grader/kit && . ./kit.env && grader warm --assignment "$ASSIGNMENT"  # the references do not depend on the profile
