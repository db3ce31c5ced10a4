# motor-phm server image: a static binary on distroless/static.
#
#   docker build -f docker/Dockerfile -t motor-phm .
#   docker run -p 8080:8080 -p 50051:50051 -v phm-data:/data motor-phm
#
# No protoc and no libsqlite3 are needed: build.rs compiles the proto with the pure-Rust
# protox, and SQLite is bundled by libsqlite3-sys. `--target` is explicit so that build
# scripts are not linked statically (only the final binary is).

FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    RUSTFLAGS="-C target-feature=+crt-static" \
    cargo build --release --locked --target x86_64-unknown-linux-gnu --bin motor-phm \
 && cp target/x86_64-unknown-linux-gnu/release/motor-phm /motor-phm \
 && strip /motor-phm \
 && mkdir -p /data-dir

FROM gcr.io/distroless/static-debian12:nonroot
COPY --from=build /motor-phm /usr/local/bin/motor-phm
# distroless has no shell to mkdir: ship an empty /data owned by the nonroot user (65532),
# so a fresh named volume mounted there is writable.
COPY --from=build --chown=65532:65532 /data-dir /data
# Listen on all interfaces inside the container; the database lives on the volume.
ENV HTTP_ADDR=0.0.0.0:8080 \
    GRPC_ADDR=0.0.0.0:50051 \
    DATABASE_URL=sqlite:///data/motor-phm.db \
    RUST_LOG=motor_phm=info,tower_http=info
VOLUME ["/data"]
WORKDIR /data
EXPOSE 8080 50051
USER nonroot
ENTRYPOINT ["/usr/local/bin/motor-phm"]
CMD ["serve"]
