# contractflight: one image, every service (the command picks which).
#   docker build -f deploy/Dockerfile -t contractflight .
#   docker run --rm --network host contractflight router
FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 CF_LOG=INFO
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/contractflight
COPY pyproject.toml README.md ./
COPY schemas schemas
COPY services services
COPY bridge bridge
COPY deploy deploy
RUN pip install --no-cache-dir .
ENTRYPOINT ["contractflight"]
CMD ["--help"]
