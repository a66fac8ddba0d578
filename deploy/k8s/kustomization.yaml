# kubectl apply -k deploy/k8s  (into the current namespace, or add -n NAMESPACE).
# Create the Secret `stirl-tokens` first (secret.example.yaml tells how).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - pvc.yaml
  - server-deployment.yaml
  - server-service.yaml
  - worker-deployment.yaml
labels:
  - pairs:
      app.kubernetes.io/part-of: stirl
# Point these at your registry, e.g. `kustomize edit set image stirl-server=REGISTRY/stirl-server:TAG`.
images:
  - name: stirl-server
    newTag: 0.1.0
  - name: stirl-worker
    newTag: 0.1.0
