services:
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

volumes:
  gantry-data:
