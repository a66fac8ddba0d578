# The server's data folder: registry.sqlite, run folders, checkpoints, datasets.
# ReadWriteOnce and one server replica: SQLite wants a single writer on a local
# (block) volume, not a shared network filesystem.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: stirl-data
  labels:
    app.kubernetes.io/name: stirl-server
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 20Gi
