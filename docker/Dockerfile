# shearlab serve in a container. Build from the repository root:
#   docker build -f docker/Dockerfile -t shearlab .
# Multi-stage: the dashboard (npm), a Rust build stage that embeds it, then a slim runtime
# with a non-root user and a volume for the SQLite database (keep it on a local volume: WAL
# does not work on network file systems).

FROM node:20-bookworm-slim AS web
WORKDIR /src/web
COPY web/package.json web/package-lock.json ./
RUN npm ci
COPY web/index.html web/vite.config.js ./
COPY web/src ./src
RUN npm run build

FROM rust:1-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY migrations ./migrations
COPY examples ./examples
COPY --from=web /src/web/dist ./web/dist
RUN cargo build --release --locked && strip target/release/shearlab

FROM debian:bookworm-slim
RUN useradd --system --create-home --home-dir /var/lib/shearlab --uid 10001 shearlab
COPY --from=build /src/target/release/shearlab /usr/local/bin/shearlab
USER shearlab
WORKDIR /var/lib/shearlab
VOLUME ["/var/lib/shearlab/data"]
# A container listens beyond loopback, so it serves shared-lab style: tokens required. Make a
# lab and a token inside it: docker exec CONTAINER shearlab admin create-lab NAME, then
# shearlab admin create-token --lab NAME --scope admin.
ENV SHEARLAB_ADDR=0.0.0.0:8080 \
    SHEARLAB_AUTH=token \
    SHEARLAB_DB=sqlite:///var/lib/shearlab/data/shearlab.db \
    RUST_LOG=info
EXPOSE 8080
ENTRYPOINT ["shearlab"]
CMD ["serve"]
