services:
  # the embedded default: one server, the digital twin, SQLite in the volume (docker compose up)
  gantry-lab:
    build: .
    image: gantry-lab:latest
    ports:
      - "8000:8000"
    environment:
      GANTRY_BACKEND: sim
    volumes:
      - gantry-data:/data
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health')"]
      interval: 10s
      timeout: 3s
      retries: 5
    restart: unless-stopped

  # a lab of rigs (docker compose --profile lab up): Redis between two web replicas and two twin rig agents,
  # PostgreSQL for the records both replicas share (the class, bookings, runs, notebooks, recordings).
  # On a real lab each agent runs on the PC its board is wired to: gantry-lab rig --id ID --backend quanser
  # --broker redis://HOST:6379. Put any load balancer in front of the replicas (websockets pass through).
  redis:
    profiles: [lab]
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "no"]  # its default snapshots keep the queues over a restart
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 5
    restart: unless-stopped

  postgres:
    profiles: [lab]
    image: postgres:16-alpine
    environment:
      POSTGRES_USER: gantry
      POSTGRES_PASSWORD: ${GANTRY_PG_PASSWORD:-gantry}
      POSTGRES_DB: gantry
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "gantry", "-d", "gantry"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  web-a: &web
    profiles: [lab]
    image: gantry-lab:latest
    build: .
    depends_on:
      redis: {condition: service_healthy}
      postgres: {condition: service_healthy}
    command: ["gantry-lab", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data",
              "--broker", "redis://redis:6379/0",
              "--database", "postgresql://gantry:${GANTRY_PG_PASSWORD:-gantry}@postgres:5432/gantry"]
    environment:  # the instructor's key from your shell (one key for both replicas: export it first)
      - GANTRY_REPLICA_ID=web-a
      - GANTRY_INSTRUCTOR_KEY
    ports:
      - "8001:8000"
    volumes:
      - web-a-data:/data
    restart: unless-stopped

  web-b:
    <<: *web
    environment:
      - GANTRY_REPLICA_ID=web-b
      - GANTRY_INSTRUCTOR_KEY
    ports:
      - "8002:8000"
    volumes:
      - web-b-data:/data

  rig-1: &rig
    profiles: [lab]
    image: gantry-lab:latest
    build: .
    depends_on:
      redis: {condition: service_healthy}
    command: ["gantry-lab", "rig", "--id", "twin-1", "--name", "Twin rig 1", "--backend", "sim",
              "--broker", "redis://redis:6379/0"]
    volumes:
      - rig-data:/data
    restart: unless-stopped

  rig-2:
    <<: *rig
    command: ["gantry-lab", "rig", "--id", "twin-2", "--name", "Twin rig 2", "--backend", "sim",
              "--broker", "redis://redis:6379/0"]

volumes:
  gantry-data:
  web-a-data:
  web-b-data:
  rig-data:
  redis-data:
  postgres-data:
