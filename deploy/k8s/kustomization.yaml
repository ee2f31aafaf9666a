# imutwin on Kubernetes: the service (Deployment, Service, HorizontalPodAutoscaler,
# PodDisruptionBudget, settings), a Dask cluster for campaigns as plain Deployments (scheduler,
# workers), the shared campaign volume and a NetworkPolicy for Dask's port. docs/scaling.md says
# what runs where; tests/test_deploy_files.py validates every file here against the Kubernetes
# schemas (strict) and checks them against the code.
#
#   printf 'rig-3:%s\n' "$(printf %s "$KEY" | sha256sum | cut -d' ' -f1)" > deploy/k8s/keys.txt
#   kubectl apply -k deploy/k8s          # fails until keys.txt exists: no key file, no deployment
#
# secret-api-keys.example.yaml shows the Secret this generates (not applied).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/part-of: imutwin
resources:
  - configmap-settings.yaml
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - pdb.yaml
  - pvc-campaigns.yaml
  - dask-scheduler-deployment.yaml
  - dask-scheduler-service.yaml
  - dask-worker-deployment.yaml
  - networkpolicy-dask.yaml
secretGenerator:
  - name: imutwin-api-keys
    files:
      - keys.txt
# the image built from the repository's Dockerfile, pushed to your registry
images:
  - name: imutwin
    newName: registry.example.com/imutwin
    newTag: "0.1.0"
