# Actors on any node: they ask the learner for the run's config over gRPC (GetRunConfig), stream
# episodes and receive weights over it; scale with `kubectl scale deployment/fetchrl-actor`.
# Each pod's actor id is derived from its host name, so a restarted pod keeps its id.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: fetchrl-actor
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: fetchrl-actor
  template:
    metadata:
      labels:
        app.kubernetes.io/name: fetchrl-actor
    spec:
      containers:
        - name: actor
          image: fetchrl:latest
          imagePullPolicy: Never
          args:
            - actor
            - --learner
            - http://fetchrl-learner:50051
            - --token-file
            - /var/run/secrets/fetchrl/token
          env:
            - name: FETCHRL_RUN_DIR
              value: /var/lib/fetchrl/remote
            - name: FETCHRL_WAIT_CONFIG_S
              value: "300"
            - name: FETCHRL_ENVS
              value: "1"
          resources:
            requests:
              cpu: "1"
              memory: 256Mi
          volumeMounts:
            - name: scratch
              mountPath: /var/lib/fetchrl
            - name: token
              mountPath: /var/run/secrets/fetchrl
              readOnly: true
      volumes:
        - name: scratch
          emptyDir: {}
        - name: token
          secret:
            secretName: fetchrl-token
