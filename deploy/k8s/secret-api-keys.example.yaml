# What kustomization.yaml's secretGenerator makes from deploy/k8s/keys.txt (not applied itself).
# keys.txt holds SHA-256 digests of the API keys, one per line, optionally named (README,
# "Deployment"); the key below is a placeholder, never a real digest. An empty file stops the
# service at startup rather than serving without keys.
apiVersion: v1
kind: Secret
metadata:
  name: imutwin-api-keys
  labels:
    app.kubernetes.io/name: imutwin
type: Opaque
stringData:
  keys.txt: |
    # name:sha256-hex-digest-of-the-key
    rig-3:REPLACE-WITH-printf-%s-KEY-sha256sum
