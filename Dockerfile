FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md LICENSE constraints.txt ./
COPY gantry_core gantry_core
COPY backend backend
COPY frontend frontend
RUN pip install --no-cache-dir -c constraints.txt . && useradd -m gantry && mkdir /data && chown gantry /data
USER gantry
# the twin's compile cache goes in the data volume (the installed package is not the user's to write): a new
# container starts warm
ENV GANTRY_DATA_DIR=/data GANTRY_HOST=0.0.0.0 NUMBA_CACHE_DIR=/data/numba-cache
EXPOSE 8000
CMD ["gantry-lab", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]
