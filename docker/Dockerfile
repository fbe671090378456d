# Multi-stage image of the `auxetic` binary (API, workers and command-line tools).
# Build from the repository root:  docker build -f docker/Dockerfile -t auxetic .

FROM rust:1.95-bookworm AS build
WORKDIR /src
# cmake and clang build aws-lc (rustls' crypto provider).
RUN apt-get update && apt-get install -y --no-install-recommends cmake clang && rm -rf /var/lib/apt/lists/*
COPY . .
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked -p server --bin auxetic \
    && cp target/release/auxetic /usr/local/bin/auxetic

FROM debian:bookworm-slim AS runtime
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates curl && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home-dir /data auxetic && mkdir -p /data && chown auxetic /data
COPY --from=build /usr/local/bin/auxetic /usr/local/bin/auxetic
USER auxetic
WORKDIR /data
ENV AUXETIC_DATA_DIR=/data \
    AUXETIC_LISTEN=0.0.0.0:8080
EXPOSE 8080
HEALTHCHECK --interval=10s --timeout=3s CMD curl -fsS http://127.0.0.1:8080/livez || exit 1
ENTRYPOINT ["/usr/local/bin/auxetic"]
CMD ["serve"]
