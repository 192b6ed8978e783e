# fetchrl on one host: a learner, N actors and an evaluator over iceoryx2 shared memory.
#
#   deploy/build-image.sh                                   # once: the image, from our own files
#   docker compose -f deploy/compose.yaml up --scale actor=2     # (Debian's 1.29: docker-compose)
#   fetchrl status --addr 127.0.0.1:50051 --token-file deploy/secrets/token
#
# Actors reaching the learner over gRPC instead, as actors on other hosts do:
#   docker compose -f deploy/compose.yaml --profile grpc up --scale actor=0 --scale actor-grpc=2
#
# Settings (environment variables of the `docker compose` command; all optional):
#   FETCHRL_TASK, FETCHRL_ALGO, FETCHRL_PRESET, FETCHRL_EPOCHS, FETCHRL_SEED  what to train
#   FETCHRL_SET        extra `key=value` overrides, space-separated (e.g. "agent.batch_size=512")
#   FETCHRL_CONFIG_FILE  a TOML config file on the host: add -f deploy/compose.config-file.yaml
#   FETCHRL_RUN        run name: metrics, config and checkpoints land in deploy/runs/$FETCHRL_RUN
#   FETCHRL_RUNS       host directory (or volume) holding the runs (default deploy/runs)
#   FETCHRL_GRPC_PUBLISH  host side of the learner's gRPC port (default 127.0.0.1:50051;
#                      0.0.0.0:50051 to let actors on other hosts in)
#   FETCHRL_IPC_PREFIX prefix of the stack's iceoryx2 files (default iceoryx2's iox2_)
#   FETCHRL_SHM        /dev/shm of the stack (default 256m; ~0.6 MB per actor for weights)
#   FETCHRL_IMAGE      image (default fetchrl:latest)
# A learner that is restarted continues from its last checkpoint (--continue); a fresh run
# needs a new FETCHRL_RUN or an empty run directory.

x-image: &image ${FETCHRL_IMAGE:-fetchrl:latest}

services:
  learner:
    image: *image
    command: ["learner", "--init", "--continue"]
    environment:
      FETCHRL_RUN_DIR: /var/lib/fetchrl/${FETCHRL_RUN:-run}
      FETCHRL_IPC_PREFIX: ${FETCHRL_IPC_PREFIX:-}
      FETCHRL_TASK: ${FETCHRL_TASK:-push}
      FETCHRL_ALGO: ${FETCHRL_ALGO:-ddpg}
      FETCHRL_PRESET: ${FETCHRL_PRESET:-fast}
      FETCHRL_EPOCHS: ${FETCHRL_EPOCHS:-400}
      FETCHRL_SEED: ${FETCHRL_SEED:-0}
      FETCHRL_CONFIG: ${FETCHRL_CONFIG:-}
      FETCHRL_SET: >-
        grpc.enabled=true grpc.bind=0.0.0.0:50051
        grpc.token_file=/run/secrets/fetchrl_token ${FETCHRL_SET:-}
    # Owns the IPC namespace and /dev/shm that the actors and the evaluator join.
    ipc: shareable
    shm_size: ${FETCHRL_SHM:-256m}
    volumes:
      - ${FETCHRL_RUNS:-./runs}:/var/lib/fetchrl
      - iceoryx2:/tmp/iceoryx2
    ports:
      - "${FETCHRL_GRPC_PUBLISH:-127.0.0.1:50051}:50051"
    secrets: [fetchrl_token]
    healthcheck:
      # gRPC health (no token needed for it).
      test: ["CMD", "/usr/local/bin/fetchrl", "status", "--health", "--addr", "127.0.0.1:50051"]
      interval: 2s
      timeout: 5s
      retries: 60
    restart: on-failure
    stop_grace_period: 60s

  actor:
    image: *image
    command: ["actor"]
    environment:
      FETCHRL_RUN_DIR: /var/lib/fetchrl/${FETCHRL_RUN:-run}
      FETCHRL_IPC_PREFIX: ${FETCHRL_IPC_PREFIX:-}
      FETCHRL_WAIT_CONFIG_S: "120"
      FETCHRL_ENVS: ${FETCHRL_ENVS:-1}
    ipc: "service:learner"
    volumes:
      - ${FETCHRL_RUNS:-./runs}:/var/lib/fetchrl:ro
      - iceoryx2:/tmp/iceoryx2
    depends_on:
      learner:
        condition: service_healthy
    restart: on-failure

  evaluator:
    image: *image
    command: ["evaluator"]
    environment:
      FETCHRL_RUN_DIR: /var/lib/fetchrl/${FETCHRL_RUN:-run}
      FETCHRL_IPC_PREFIX: ${FETCHRL_IPC_PREFIX:-}
      FETCHRL_WAIT_CONFIG_S: "120"
    ipc: "service:learner"
    volumes:
      - ${FETCHRL_RUNS:-./runs}:/var/lib/fetchrl
      - iceoryx2:/tmp/iceoryx2
    depends_on:
      learner:
        condition: service_healthy
    restart: on-failure

  # An actor that shares nothing with the learner but its address and token, as on another host.
  actor-grpc:
    image: *image
    profiles: ["grpc"]
    command: ["actor", "--learner", "http://learner:50051", "--token-file", "/run/secrets/fetchrl_token"]
    environment:
      FETCHRL_RUN_DIR: /var/lib/fetchrl/remote
      FETCHRL_WAIT_CONFIG_S: "120"
      FETCHRL_ENVS: ${FETCHRL_ENVS:-1}
    secrets: [fetchrl_token]
    depends_on:
      learner:
        condition: service_healthy
    restart: on-failure

secrets:
  fetchrl_token:
    file: ${FETCHRL_TOKEN_FILE:-./secrets/token}

volumes:
  # iceoryx2's runtime directory, shared by every process of the stack and held in memory: it
  # vanishes with the stack, so no stale node or service outlives `down`.
  iceoryx2:
    driver_opts:
      type: tmpfs
      device: tmpfs
