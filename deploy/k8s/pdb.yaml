# Node drains take one service pod at a time.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: imutwin
  labels:
    app.kubernetes.io/name: imutwin
    app.kubernetes.io/component: api
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: imutwin
      app.kubernetes.io/component: api
