# Dask's protocol runs whatever code a client sends, so only this application's own pods (the
# service and the Dask pods) may reach the scheduler and the workers (workers talk to each other
# and the service gathers from them on ports they pick). Needs a CNI that enforces NetworkPolicy;
# the kubelet's probes come from the node, which the common CNIs allow.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: dask
  labels:
    app.kubernetes.io/name: imutwin
spec:
  podSelector:
    matchExpressions:
      - key: app.kubernetes.io/component
        operator: In
        values: [dask-scheduler, dask-worker]
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: imutwin
