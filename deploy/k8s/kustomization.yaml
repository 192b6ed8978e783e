# fetchrl on Kubernetes: one learner pod (learner + evaluator over iceoryx2 in the pod's shared
# memory) and a scalable Deployment of actors that reach it over gRPC from any node.
#   kubectl create secret generic fetchrl-token --from-file=token=deploy/secrets/token
#   kubectl apply -k deploy/k8s
#   kubectl scale deployment/fetchrl-actor --replicas=8
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - learner.yaml
  - actor.yaml
labels:
  - pairs:
      app.kubernetes.io/part-of: fetchrl
