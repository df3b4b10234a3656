# Multi-stage build of heatflex: the binary, the data, the shipped policies, and a Python
# environment with FMPy and the onnxruntime wheel (whose libonnxruntime the service loads).
FROM rust:1.95-bookworm AS build
RUN apt-get update && apt-get install -y --no-install-recommends python3-dev && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin heatflex

FROM debian:bookworm-slim
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates python3 python3-venv libpython3.11 \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY requirements.txt /app/requirements.txt
RUN python3 -m venv /app/.venv \
 && /app/.venv/bin/pip install --no-cache-dir -r /app/requirements.txt
COPY --from=build /src/target/release/heatflex /usr/local/bin/heatflex
COPY data/ /app/data/
COPY policies/ /app/policies/
ENV HEATFLEX_VENV=/app/.venv \
    HEATFLEX_POLICIES=/app/policies \
    HEATFLEX_BIND=0.0.0.0:8080 \
    HEATFLEX_DB=/var/lib/heatflex/heatflex.db
RUN mkdir -p /var/lib/heatflex
EXPOSE 8080
ENTRYPOINT ["heatflex"]
CMD ["serve"]
