# Multi-stage build of the heatflex binary. The runtime image carries the binary, the data files
# and a Python environment for the components that need one (FMPy for FMU plants, the ONNX
# Runtime library for the policies), as they are added.
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin heatflex

FROM debian:bookworm-slim
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY --from=build /src/target/release/heatflex /usr/local/bin/heatflex
COPY data/ /app/data/
ENV HEATFLEX_DATA_DIR=/app/data
ENTRYPOINT ["heatflex"]
CMD ["simulate", "--controller", "rbc", "--start", "2024-01-01", "--end", "2024-04-01"]
