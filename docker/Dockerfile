# zenarm images: build every binary in the Rust image, run them from a slim Debian image
# as a non-root user. Build from the repository root:
#
#   docker build -f docker/Dockerfile -t zenarm:latest .
#
# The image holds /usr/local/bin/{zenarm,zenarm-sim,zenarm-reactive,zenarm-optimizer}
# and /opt/zenarm/{config,assets}; the working directory is /opt/zenarm, so the config
# paths of the repository (config/zenoh/router.json5, ...) work as they are.

FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked \
        -p zenarm-cli -p zenarm-sim -p zenarm-reactive -p zenarm-optimizer \
    && mkdir /out \
    && cp target/release/zenarm target/release/zenarm-sim \
          target/release/zenarm-reactive target/release/zenarm-optimizer /out/

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --create-home --home-dir /home/zenarm zenarm
COPY --from=build /out/ /usr/local/bin/
COPY config/ /opt/zenarm/config/
COPY assets/ /opt/zenarm/assets/
WORKDIR /opt/zenarm
USER zenarm
EXPOSE 7447
ENTRYPOINT ["zenarm"]
CMD ["--help"]
