# docker compose -f docker/compose.yaml up --build
# Tokens are required (SHEARLAB_AUTH=token in the image); make a lab and a token:
#   docker compose -f docker/compose.yaml exec shearlab shearlab admin create-lab mylab
#   docker compose -f docker/compose.yaml exec shearlab shearlab admin create-token --lab mylab --scope admin
services:
  shearlab:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - shearlab-data:/var/lib/shearlab/data
    environment:
      SHEARLAB_WORKERS: "2"
    stop_grace_period: 30s
volumes:
  shearlab-data:
