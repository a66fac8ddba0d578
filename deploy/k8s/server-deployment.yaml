apiVersion: apps/v1
kind: Deployment
metadata:
  name: stirl-server
  labels:
    app.kubernetes.io/name: stirl-server
spec:
  # One server owns the SQLite registry on the PVC. Recreate stops the old pod
  # (which checkpoints its jobs on SIGTERM) before the new one mounts the volume.
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: stirl-server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: stirl-server
    spec:
      # Longer than STIRL_SHUTDOWN_DEADLINE_S (10 s), the time learners get to checkpoint.
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: server
          image: stirl-server:0.1.0
          imagePullPolicy: IfNotPresent
          env:
            - name: STIRL_LISTEN
              value: "0.0.0.0:50051"
            - name: STIRL_METRICS_LISTEN
              value: "0.0.0.0:9464"
            - name: STIRL_DATA_DIR
              value: /data
            # Without both tokens a server on 0.0.0.0 refuses to start.
            - name: STIRL_CLIENT_TOKEN
              valueFrom:
                secretKeyRef:
                  name: stirl-tokens
                  key: client-token
            - name: STIRL_WORKER_TOKEN
              valueFrom:
                secretKeyRef:
                  name: stirl-tokens
                  key: worker-token
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9464
          # Kubernetes' own gRPC probe calls grpc.health.v1.Health/Check, which needs
          # no token. It speaks plaintext only: with TLS on, use the exec probe in
          # docs/deploy.md ("TLS") instead.
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 2
            failureThreshold: 60
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            timeoutSeconds: 5
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 20
            timeoutSeconds: 5
            failureThreshold: 3
          resources:
            # The learner: one thread per running job by default (learner.threads),
            # plus the replay buffer (1e6 transitions by default) and libtorch.
            requests:
              cpu: "1"
              memory: 2Gi
            limits:
              cpu: "4"
              memory: 8Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /data
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: stirl-data
        - name: tmp
          emptyDir: {}
