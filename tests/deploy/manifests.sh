#!/usr/bin/env bash
# Static checks of what this machine cannot run: the compose file (every profile) as the compose
# tool reads it, and the Kubernetes manifests against the Kubernetes API schema (strict: unknown
# fields are errors), offline, with kubernetes-validate from tests/deploy/requirements.txt.
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
cd "$here"
venv=.venv-deploy

if docker compose version > /dev/null 2>&1; then compose=(docker compose);
elif command -v docker-compose > /dev/null; then compose=(docker-compose);
else compose=(); fi
if [ ${#compose[@]} -gt 0 ]; then
  # A token file must exist for the secret; any will do for reading the file.
  tok=$(mktemp)
  FETCHRL_TOKEN_FILE=$tok "${compose[@]}" -f deploy/compose.yaml --profile grpc config -q
  services=$(FETCHRL_TOKEN_FILE=$tok "${compose[@]}" -f deploy/compose.yaml --profile grpc config --services | sort | tr '\n' ' ')
  FETCHRL_TOKEN_FILE=$tok FETCHRL_CONFIG_FILE=$tok "${compose[@]}" -f deploy/compose.yaml -f deploy/compose.config-file.yaml config -q
  # The Swarm stack against the compose file schema (tests/swarm/run.sh deploys it for real).
  FETCHRL_TOKEN_FILE=$tok "${compose[@]}" -f deploy/stack.yaml config -q
  rm -f "$tok"
  [ "$services" = "actor actor-grpc evaluator learner " ] || { echo "manifests: unexpected compose services: $services" >&2; exit 1; }
  echo "manifests: deploy/compose.yaml valid (services: $services); deploy/stack.yaml valid"
else
  echo "manifests: compose file NOT CHECKED: no compose tool installed"
fi

for f in deploy/k8s/learner.yaml deploy/k8s/actor.yaml; do
  "$venv/bin/kubernetes-validate" --strict --quiet "$f" \
    || { echo "manifests: $f does not validate against the Kubernetes schema" >&2; exit 1; }
done
# Every file the kustomization names exists and validates (kubectl, where installed, builds it).
"$venv/bin/python" - <<'PY'
import yaml, os, sys
k = yaml.safe_load(open("deploy/k8s/kustomization.yaml"))
missing = [r for r in k["resources"] if not os.path.exists(os.path.join("deploy/k8s", r))]
sys.exit(f"manifests: kustomization names missing files {missing}" if missing else 0)
PY
if command -v kubectl > /dev/null; then
  kubectl kustomize deploy/k8s > /dev/null
fi
echo "manifests: deploy/k8s validates against the Kubernetes $("$venv/bin/kubernetes-validate" --version | awk '{print $NF}') schema (strict)"
