# fetchrl on a Docker Swarm: the learner and the evaluator on a manager node (they share its
# run volume and, through two tmpfs volumes, iceoryx2's shared memory), actors as a replicated
# service on the other nodes, reaching the learner over gRPC on an overlay network.
#
#   deploy/build-image.sh; docker save fetchrl:latest | docker -H NODE load   # each node, no registry
#   docker stack deploy -c deploy/stack.yaml fetchrl
#   docker service scale fetchrl_actor=6
#   fetchrl status --addr MANAGER:50051 --token-file deploy/secrets/token
#   docker stack rm fetchrl; docker volume rm fetchrl_shm fetchrl_iceoryx2   # runs stay in fetchrl_runs
#
# Settings (environment of `docker stack deploy`; all optional): FETCHRL_TASK, FETCHRL_ALGO,
# FETCHRL_PRESET, FETCHRL_EPOCHS, FETCHRL_SEED, FETCHRL_SET (extra key=value overrides) as in
# compose.yaml; FETCHRL_RUN (run name), FETCHRL_RUNS (the manager's directory or volume of runs,
# default the volume fetchrl_runs), FETCHRL_ACTORS (replicas, default 2), FETCHRL_ENVS (envs per
# actor), FETCHRL_GRPC_PORT (the manager's published port, default 50051), FETCHRL_TOKEN_FILE
# (default ./secrets/token, made by build-image.sh), FETCHRL_LEARNER_NODE and FETCHRL_ACTOR_NODES
# (placement constraints), FETCHRL_SHM, FETCHRL_IMAGE.
#
# The learner is reached by DNS (endpoint_mode: dnsrr) and its port published in host mode: one
# learner needs no load balancing, and this needs no IPVS in the nodes' kernels (the routing mesh
# and service VIPs do). A restarted learner continues from its last checkpoint (--continue).
version: "3.8"

x-image: &image ${FETCHRL_IMAGE:-fetchrl:latest}

services:
  learner:
    image: *image
    command: ["learner", "--init", "--continue"]
    environment:
      FETCHRL_RUN_DIR: /var/lib/fetchrl/${FETCHRL_RUN:-run}
      FETCHRL_TASK: ${FETCHRL_TASK:-push}
      FETCHRL_ALGO: ${FETCHRL_ALGO:-ddpg}
      FETCHRL_PRESET: ${FETCHRL_PRESET:-fast}
      FETCHRL_EPOCHS: ${FETCHRL_EPOCHS:-400}
      FETCHRL_SEED: ${FETCHRL_SEED:-0}
      FETCHRL_SET: >-
        grpc.enabled=true grpc.bind=0.0.0.0:50051
        grpc.token_file=/run/secrets/fetchrl_token ${FETCHRL_SET:-}
    volumes:
      - ${FETCHRL_RUNS:-runs}:/var/lib/fetchrl
      - shm:/dev/shm
      - iceoryx2:/tmp/iceoryx2
    ports:
      - target: 50051
        published: ${FETCHRL_GRPC_PORT:-50051}
        protocol: tcp
        mode: host
    networks: [fetchrl]
    secrets: [fetchrl_token]
    healthcheck:
      # gRPC health (no token needed for it).
      test: ["CMD", "/usr/local/bin/fetchrl", "status", "--health", "--addr", "127.0.0.1:50051"]
      interval: 2s
      timeout: 5s
      retries: 60
    stop_grace_period: 60s
    deploy:
      endpoint_mode: dnsrr
      replicas: 1
      placement:
        constraints: ["${FETCHRL_LEARNER_NODE:-node.role == manager}"]
      restart_policy:
        condition: on-failure
        delay: 2s

  # Beside the learner: it reads epoch-end weights from iceoryx2 and writes metrics.jsonl.
  evaluator:
    image: *image
    command: ["evaluator"]
    environment:
      FETCHRL_RUN_DIR: /var/lib/fetchrl/${FETCHRL_RUN:-run}
      FETCHRL_WAIT_CONFIG_S: "300"
    volumes:
      - ${FETCHRL_RUNS:-runs}:/var/lib/fetchrl
      - shm:/dev/shm
      - iceoryx2:/tmp/iceoryx2
    networks: [fetchrl]
    deploy:
      placement:
        constraints: ["${FETCHRL_LEARNER_NODE:-node.role == manager}"]
      restart_policy:
        condition: on-failure
        delay: 2s

  # Actors share nothing with the learner but its name and token. The host name names the node
  # and the slot: `fetchrl status` shows where each actor runs, and ids differ across nodes.
  actor:
    image: *image
    command: ["actor", "--learner", "http://learner:50051", "--token-file", "/run/secrets/fetchrl_token"]
    hostname: "{{.Node.Hostname}}-actor-{{.Task.Slot}}"
    environment:
      FETCHRL_RUN_DIR: /var/lib/fetchrl/remote
      FETCHRL_WAIT_CONFIG_S: "300"
      FETCHRL_ENVS: ${FETCHRL_ENVS:-1}
    networks: [fetchrl]
    secrets: [fetchrl_token]
    # No health check: an actor that cannot reach the learner keeps its unacknowledged episodes
    # and retries by itself; restarting it for that (as an unhealthy task would be) loses them.
    stop_grace_period: 20s
    deploy:
      replicas: ${FETCHRL_ACTORS:-2}
      placement:
        constraints: ["${FETCHRL_ACTOR_NODES:-node.role == worker}"]
        preferences:
          - spread: node.id
      restart_policy:
        condition: on-failure
        delay: 2s
      update_config:
        parallelism: 2
        order: start-first

networks:
  fetchrl:
    driver: overlay
    attachable: true

secrets:
  fetchrl_token:
    file: ${FETCHRL_TOKEN_FILE:-./secrets/token}

volumes:
  runs: {}
  # iceoryx2's shared memory and runtime directory, in memory: nothing outlives the containers.
  shm:
    driver_opts:
      type: tmpfs
      device: tmpfs
      o: size=${FETCHRL_SHM:-256m}
  iceoryx2:
    driver_opts:
      type: tmpfs
      device: tmpfs
