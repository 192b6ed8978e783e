# The learner and the evaluator share the pod's /dev/shm and iceoryx2 runtime directory; the run
# directory (config, metrics.jsonl, checkpoints) is a persistent volume, so a rescheduled learner
# continues from its last checkpoint (--continue).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: fetchrl-runs
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 10Gi
---
apiVersion: v1
kind: ConfigMap
metadata:
  name: fetchrl-run
data:
  FETCHRL_RUN_DIR: /var/lib/fetchrl/run
  FETCHRL_TASK: push
  FETCHRL_ALGO: ddpg
  FETCHRL_PRESET: fast
  FETCHRL_EPOCHS: "400"
  FETCHRL_SEED: "0"
  FETCHRL_SET: >-
    grpc.enabled=true grpc.bind=0.0.0.0:50051
    grpc.token_file=/var/run/secrets/fetchrl/token
    transport.max_actors=64
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: fetchrl-learner
spec:
  replicas: 1
  # Never two learners on one run directory.
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: fetchrl-learner
  template:
    metadata:
      labels:
        app.kubernetes.io/name: fetchrl-learner
    spec:
      containers:
        - name: learner
          image: fetchrl:latest
          # Air-gapped: the image is loaded onto the nodes (docker save | ctr -n k8s.io images import).
          imagePullPolicy: Never
          args: ["learner", "--init", "--continue"]
          envFrom:
            - configMapRef:
                name: fetchrl-run
          ports:
            - name: grpc
              containerPort: 50051
          readinessProbe:
            grpc:
              port: 50051
              service: fetchrl.v1.Training
            periodSeconds: 5
          livenessProbe:
            grpc:
              port: 50051
              service: fetchrl.v1.Training
            initialDelaySeconds: 30
            periodSeconds: 20
          resources:
            requests:
              cpu: "2"
              memory: 4Gi
          volumeMounts: &mounts
            - name: runs
              mountPath: /var/lib/fetchrl
            - name: shm
              mountPath: /dev/shm
            - name: iceoryx2
              mountPath: /tmp/iceoryx2
            - name: token
              mountPath: /var/run/secrets/fetchrl
              readOnly: true
        - name: evaluator
          image: fetchrl:latest
          imagePullPolicy: Never
          args: ["evaluator"]
          env:
            - name: FETCHRL_RUN_DIR
              value: /var/lib/fetchrl/run
            - name: FETCHRL_WAIT_CONFIG_S
              value: "300"
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
          volumeMounts: *mounts
      volumes:
        - name: runs
          persistentVolumeClaim:
            claimName: fetchrl-runs
        - name: shm
          emptyDir:
            medium: Memory
            sizeLimit: 256Mi
        - name: iceoryx2
          emptyDir:
            medium: Memory
            sizeLimit: 16Mi
        - name: token
          secret:
            secretName: fetchrl-token
---
apiVersion: v1
kind: Service
metadata:
  name: fetchrl-learner
spec:
  selector:
    app.kubernetes.io/name: fetchrl-learner
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
