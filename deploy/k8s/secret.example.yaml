# EXAMPLE ONLY, and not in kustomization.yaml: the values are placeholders the server
# refuses (too short). Create the real Secret with random tokens instead:
#
#   kubectl create secret generic stirl-tokens \
#     --from-literal=client-token="$(openssl rand -hex 32)" \
#     --from-literal=worker-token="$(openssl rand -hex 32)"
#
# The two tokens must differ. The `stirl` CLI needs the client token:
#   kubectl get secret stirl-tokens -o jsonpath='{.data.client-token}' | base64 -d
apiVersion: v1
kind: Secret
metadata:
  name: stirl-tokens
type: Opaque
stringData:
  client-token: REPLACE-ME
  worker-token: REPLACE-ME-TOO
