# motor-phm server image for machines with a registry: builds a static binary in a Rust
# image, runs it on distroless/static (nonroot).
#
#   docker build -f docker/Dockerfile -t motor-phm .
#   docker run -p 127.0.0.1:8080:8080 -p 127.0.0.1:50051:50051 -v phm-data:/data motor-phm
#
# Any architecture the Rust image exists for (amd64, arm64, ...): the target triple is the build
# host's own (`rustc -vV`), so `docker buildx build --platform linux/arm64` builds an aarch64
# binary. No protoc and no libsqlite3 are needed: build.rs compiles the proto with the pure-Rust
# protox, and SQLite is bundled by libsqlite3-sys. `--target` is explicit so that build scripts
# are not linked statically (only the final binary is: `+crt-static` gives a static-pie that
# needs no libc, shell or CA bundle at run time).
#
# Without a registry, build the binary on the host and use docker/Dockerfile.scratch instead.

FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    set -eu; \
    target="$(rustc -vV | sed -n 's/^host: //p')"; \
    RUSTFLAGS="-C target-feature=+crt-static" \
      cargo build --release --locked --target "$target" --bin motor-phm; \
    cp "target/$target/release/motor-phm" /motor-phm; \
    strip /motor-phm; \
    mkdir -p /data-dir

FROM gcr.io/distroless/static-debian12:nonroot
COPY --from=build /motor-phm /usr/local/bin/motor-phm
# distroless has no shell to mkdir: ship an empty /data owned by the nonroot user (65532),
# so a fresh named volume mounted there is writable.
COPY --from=build --chown=65532:65532 /data-dir /data
# Listen on all interfaces inside the container; the database lives on the volume.
ENV HTTP_ADDR=0.0.0.0:8080 \
    GRPC_ADDR=0.0.0.0:50051 \
    DATABASE_URL=sqlite:///data/motor-phm.db \
    RUST_LOG=motor_phm=info,tower_http=info \
    NO_COLOR=1
VOLUME ["/data"]
WORKDIR /data
EXPOSE 8080 50051
USER nonroot
# No shell or curl in the image: the binary checks its own /healthz (HTTP_ADDR, with
# 0.0.0.0 probed on 127.0.0.1).
HEALTHCHECK --interval=10s --timeout=5s --start-period=10s --retries=3 \
    CMD ["/usr/local/bin/motor-phm", "healthcheck", "--timeout-ms", "4000"]
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/motor-phm"]
CMD ["serve"]
