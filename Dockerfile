# The project's image for docker-compose: the CLI, kg_api and planner, with the offline embedding model.
FROM python:3.11-slim
ENV PIP_NO_CACHE_DIR=1 PYTHONUNBUFFERED=1 HF_HUB_OFFLINE=1 EVENTKG_PROJECT_ROOT=/app
WORKDIR /app
# CPU-only torch keeps the image small where the PyTorch index is reachable; PyPI's build otherwise.
RUN pip install torch --index-url https://download.pytorch.org/whl/cpu || pip install torch
COPY pyproject.toml README.md ./
COPY kg_schema ./kg_schema
COPY services ./services
COPY migrations ./migrations
RUN pip install -e .
ENTRYPOINT ["eventkg"]
