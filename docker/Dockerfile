# shearlab serve in a container. Build from the repository root:
#   docker build -f docker/Dockerfile -t shearlab .
# Multi-stage: a Rust build stage, then a slim runtime with a non-root user and a volume for
# the SQLite database (keep it on a local volume: WAL does not work on network file systems).

FROM rust:1-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY migrations ./migrations
COPY examples ./examples
RUN cargo build --release --locked && strip target/release/shearlab

FROM debian:bookworm-slim
RUN useradd --system --create-home --home-dir /var/lib/shearlab --uid 10001 shearlab
COPY --from=build /src/target/release/shearlab /usr/local/bin/shearlab
USER shearlab
WORKDIR /var/lib/shearlab
VOLUME ["/var/lib/shearlab/data"]
ENV SHEARLAB_ADDR=0.0.0.0:8080 \
    SHEARLAB_DB=sqlite:///var/lib/shearlab/data/shearlab.db \
    RUST_LOG=info
EXPOSE 8080
ENTRYPOINT ["shearlab"]
CMD ["serve"]
