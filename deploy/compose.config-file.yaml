# Train from a TOML config file (any subset of config.toml's fields) instead of, or beside, the
# FETCHRL_* variables:
#   FETCHRL_CONFIG_FILE=$PWD/my-run.toml docker compose -f deploy/compose.yaml \
#     -f deploy/compose.config-file.yaml up --scale actor=2
services:
  learner:
    environment:
      FETCHRL_CONFIG: /etc/fetchrl/run.toml
    volumes:
      - ${FETCHRL_CONFIG_FILE:?set FETCHRL_CONFIG_FILE to a TOML config}:/etc/fetchrl/run.toml:ro
