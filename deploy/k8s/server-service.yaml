# Workers in the cluster reach the server as stirl-server:50051 (same namespace).
apiVersion: v1
kind: Service
metadata:
  name: stirl-server
  labels:
    app.kubernetes.io/name: stirl-server
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: stirl-server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: kubernetes.io/h2c
    - name: metrics
      port: 9464
      targetPort: metrics
