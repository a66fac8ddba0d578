apiVersion: apps/v1
kind: Deployment
metadata:
  name: stirl-worker
  labels:
    app.kubernetes.io/name: stirl-worker
spec:
  # Each worker serves every running job; scale with
  # `kubectl scale deployment/stirl-worker --replicas=N`.
  replicas: 4
  selector:
    matchLabels:
      app.kubernetes.io/name: stirl-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: stirl-worker
    spec:
      terminationGracePeriodSeconds: 15
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: worker
          image: stirl-worker:0.1.0
          imagePullPolicy: IfNotPresent
          env:
            # The Service in this namespace; the worker retries until it answers.
            - name: STIRL_SERVER
              value: "stirl-server:50051"
            - name: STIRL_WORKER_TOKEN
              valueFrom:
                secretKeyRef:
                  name: stirl-tokens
                  key: worker-token
          # No probes: the worker serves nothing. It reconnects by itself when the
          # server restarts, and exits (and is restarted) if its token is refused.
          resources:
            # One core per worker: it steps its envs on one thread (OMP_NUM_THREADS=1).
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              cpu: "1"
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: tmp
          emptyDir: {}
