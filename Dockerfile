# One image for every c4l service in docker-compose.yml; the compose `command:` picks the entry point:
#   APIs     uvicorn <service>.app:create_app --factory --host 0.0.0.0 --port <port>
#   workers  celery -A <service>.tasks worker -Q <queue> -c 1 --loglevel INFO
#   flower   celery -A trainer.tasks flower --port=5555
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    C4L_DATA_DIR=/var/lib/c4l

# libglib: the one system library opencv-python-headless wheels expect but do not bundle
RUN apt-get update \
    && apt-get install -y --no-install-recommends libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app

# CPU torch first, pinned, from PyTorch's CPU index: the PyPI build drags in GBs of CUDA libraries.
# requirements.txt pins the same versions, which the installed +cpu wheels already satisfy.
RUN pip install torch==2.14.1 torchvision==0.29.1 --index-url https://download.pytorch.org/whl/cpu

COPY requirements.txt ./
RUN pip install -r requirements.txt

# the project last (its dependencies are all pinned above), so code edits rebuild only this layer
COPY pyproject.toml README.md ./
COPY shared ./shared
COPY services ./services
RUN pip install --no-deps . && rm -rf build

RUN useradd --create-home --uid 10001 --user-group c4l \
    && mkdir -p /var/lib/c4l \
    && chown c4l:c4l /var/lib/c4l
USER c4l

EXPOSE 8001 8002 8003 5555
CMD ["uvicorn", "trainer.app:create_app", "--factory", "--host", "0.0.0.0", "--port", "8002"]
