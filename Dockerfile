FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY gantry_core gantry_core
COPY backend backend
COPY frontend frontend
RUN pip install --no-cache-dir . && useradd -m gantry && mkdir /data && chown gantry /data
USER gantry
ENV GANTRY_DATA_DIR=/data GANTRY_HOST=0.0.0.0 NUMBA_CACHE_DIR=/tmp/numba
EXPOSE 8000
CMD ["gantry-lab", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]
