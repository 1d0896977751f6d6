# cloudsketch, one container per service:  docker compose up --build   (see deploy/README.md)
#
#   session :50050  the front door, the only port published (on 127.0.0.1: see deploy/README.md)
#   render :50051, retrieval :50052, align :50053  reachable inside the compose network only;
#                   render and align run as several replicas (deploy.replicas), and their callers
#                   spread calls over them: a dns:/// address resolves to every replica (README, Capacity)
#   :9450-9453      each service's Prometheus /metrics (session, render, retrieval, align), inside
#                   the network only; logs are JSON lines (the image's CLOUDSKETCH_LOG_FORMAT)
#   redis           the session store (AOF on)
#   index           one-shot: builds the sketch index from the model store when there is none
#   milvus          Milvus standalone, for the milvus index backend only (`--profile milvus`):
#                   INDEX_BACKEND=milvus docker compose --profile milvus up --build
#   credentials     one-shot: the auth secret and the TLS CA and certificate, made once in a volume
#
# Every gRPC port speaks TLS with the credentials volume's certificate, render, retrieval and
# align also ask their callers for one (mTLS), and every call needs a token signed with its
# secret: `docker compose run --rm session token issue --user NAME` prints one.
#
# Every setting is a CLOUDSKETCH_<SECTION>_<FIELD> variable of that service's config dataclass
# (services/*/config.py); tests/unit/test_deploy.py checks this file against them.

x-cloudsketch: &cloudsketch
  image: cloudsketch:local
  build:
    context: .
    dockerfile: deploy/Dockerfile
  init: true
  restart: unless-stopped

x-credentials: &credentials
  # services.core.auth and services.core.tls read these; the files are the credentials job's
  CLOUDSKETCH_AUTH_SECRET_FILE: /data/credentials/auth-secret
  CLOUDSKETCH_TLS_CERT_FILE: /data/credentials/tls/tls.pem
  CLOUDSKETCH_TLS_KEY_FILE: /data/credentials/tls/tls.key
  CLOUDSKETCH_TLS_CA_FILE: /data/credentials/tls/ca.pem

x-internal-credentials: &internal-credentials
  <<: *credentials
  CLOUDSKETCH_TLS_REQUIRE_CLIENT_CERT: "true"  # only the stack's own certificate gets in

x-index-backend: &index-backend
  # faiss-flat (the default) keeps the vectors in the index volume; milvus keeps them, and the
  # catalogue, in the milvus service, which every retrieval replica then shares. A server with
  # authentication also needs CLOUDSKETCH_MILVUS_TOKEN_FILE (a file holding "user:password").
  CLOUDSKETCH_RETRIEVAL_BACKEND: ${INDEX_BACKEND:-faiss-flat}
  CLOUDSKETCH_MILVUS_URI: http://milvus:19530

x-grpc-health: &grpc-health
  interval: 10s
  timeout: 5s
  retries: 5
  start_period: 30s

services:
  redis:
    image: redis:7.4.6  # the version deploy/k8s/redis.yaml runs
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  credentials:
    <<: *cloudsketch
    # Kept when present: delete the volume to replace them (every token then has to be issued again).
    entrypoint: ["sh", "-c", "set -e; [ -f /data/credentials/auth-secret ] || cloudsketch token secret
      /data/credentials/auth-secret; cloudsketch tls init /data/credentials/tls"]
    restart: "no"
    volumes:
      - credentials:/data/credentials
    healthcheck:
      disable: true

  index:
    <<: *cloudsketch
    entrypoint: ["/app/deploy/init-index.sh"]
    restart: "no"
    environment:
      CLOUDSKETCH_RETRIEVAL_MODEL_DIR: /data/models
      # A directory inside the volume, not its mount point: the index is written to a sibling
      # temporary directory and renamed into place, which needs both on the same filesystem.
      CLOUDSKETCH_RETRIEVAL_INDEX_DIR: /data/index/current
      <<: *index-backend
      CLOUDSKETCH_RENDER_RENDERER: raycast  # the render service's: the index records it
      CLOUDSKETCH_RENDER_PLATFORM: egl
      SEED_DEMO_MODELS: "1"  # an empty model store gets the demo's parametric models
    volumes:
      - models:/data/models
      - index:/data/index
    depends_on:
      milvus:
        condition: service_healthy
        required: false  # only with --profile milvus
    healthcheck:
      disable: true

  milvus:
    # Milvus standalone with its embedded etcd and local storage, for the milvus backend.
    image: milvusdb/milvus:v2.5.2
    profiles: ["milvus"]
    command: ["milvus", "run", "standalone"]
    security_opt: ["seccomp:unconfined"]
    environment:
      ETCD_USE_EMBED: "true"
      ETCD_DATA_DIR: /var/lib/milvus/etcd
      COMMON_STORAGETYPE: local
      DEPLOY_MODE: STANDALONE
    volumes:
      - milvus-data:/var/lib/milvus
    healthcheck:
      test: ["CMD", "curl", "-f", "http://localhost:9091/healthz"]
      interval: 30s
      timeout: 20s
      retries: 3
      start_period: 90s
    restart: unless-stopped

  render:
    <<: *cloudsketch
    command: ["serve", "render"]
    expose: ["9451"]  # /metrics, for a Prometheus inside the network
    deploy:
      replicas: 2
    environment:
      <<: *internal-credentials
      CLOUDSKETCH_RENDER_HOST: 0.0.0.0
      CLOUDSKETCH_RENDER_PORT: "50051"
      CLOUDSKETCH_RENDER_MODEL_DIR: /data/models
      # raycast: rays on the CPU (Open3D's Embree), no GL. Given a GPU, set pyrender: it draws
      # through EGL on it (egl, not osmesa: OSMesa is pyrender's fallback only where EGL cannot
      # start). Build the index with the same renderer.
      CLOUDSKETCH_RENDER_RENDERER: raycast
      CLOUDSKETCH_RENDER_PLATFORM: egl
    volumes:
      - models:/data/models:ro
      - credentials:/data/credentials:ro
    depends_on:
      credentials:
        condition: service_completed_successfully
    healthcheck:
      <<: *grpc-health
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "127.0.0.1:50051"]

  retrieval:
    <<: *cloudsketch
    command: ["serve", "retrieval"]
    expose: ["9452"]  # /metrics, for a Prometheus inside the network
    environment:
      <<: [*internal-credentials, *index-backend]
      CLOUDSKETCH_RETRIEVAL_HOST: 0.0.0.0
      CLOUDSKETCH_RETRIEVAL_PORT: "50052"
      # AddModels writes new models to the store and saves the index: both read-write here.
      CLOUDSKETCH_RETRIEVAL_MODEL_DIR: /data/models
      CLOUDSKETCH_RETRIEVAL_INDEX_DIR: /data/index/current
      CLOUDSKETCH_RETRIEVAL_RENDER_ADDRESS: dns:///render:50051
    volumes:
      - models:/data/models
      - index:/data/index
      - credentials:/data/credentials:ro
    depends_on:
      credentials:
        condition: service_completed_successfully
      index:
        condition: service_completed_successfully
      render:
        condition: service_healthy
      milvus:
        condition: service_healthy
        required: false  # only with --profile milvus
    healthcheck:
      <<: *grpc-health
      start_period: 60s  # loads the index first
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "127.0.0.1:50052"]

  align:
    <<: *cloudsketch
    command: ["serve", "align"]
    expose: ["9453"]  # /metrics, for a Prometheus inside the network
    deploy:
      replicas: 2
    environment:
      <<: *internal-credentials
      CLOUDSKETCH_ALIGN_HOST: 0.0.0.0
      CLOUDSKETCH_ALIGN_PORT: "50053"
      CLOUDSKETCH_ALIGN_MODEL_DIR: /data/models
    volumes:
      - models:/data/models:ro
      - credentials:/data/credentials:ro
    depends_on:
      credentials:
        condition: service_completed_successfully
    healthcheck:
      <<: *grpc-health
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "127.0.0.1:50053"]

  session:
    <<: *cloudsketch
    command: ["serve", "session"]
    expose: ["9450"]  # /metrics, for a Prometheus inside the network
    environment:
      <<: *credentials
      CLOUDSKETCH_SESSION_HOST: 0.0.0.0
      CLOUDSKETCH_SESSION_PORT: "50050"
      CLOUDSKETCH_SESSION_MODEL_DIR: /data/models
      CLOUDSKETCH_SESSION_RENDER_ADDRESS: dns:///render:50051
      CLOUDSKETCH_SESSION_RETRIEVAL_ADDRESS: dns:///retrieval:50052
      CLOUDSKETCH_SESSION_ALIGN_ADDRESS: dns:///align:50053
      CLOUDSKETCH_REDIS_URL: redis://redis:6379/0
    volumes:
      - models:/data/models:ro
      - credentials:/data/credentials:ro
    ports:
      - "127.0.0.1:50050:50050"  # this host only; see deploy/README.md before publishing it wider
    depends_on:
      credentials:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
      render:
        condition: service_healthy
      retrieval:
        condition: service_healthy
      align:
        condition: service_healthy
    healthcheck:
      <<: *grpc-health
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "127.0.0.1:50050"]

volumes:
  models:    # the model store: <Category>/<model>.<ext>
  index:     # the sketch index, in index/current
  redis-data:
  credentials:  # auth-secret, tls/{ca.pem,tls.pem,tls.key} (the credentials job's)
  milvus-data:  # the milvus service's collections (the milvus backend's vectors and catalogue)
