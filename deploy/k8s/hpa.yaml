# More replicas when CPU is busy (the CPU request is the yardstick: deployment.yaml). Scaling down
# ends the removed pods' streams (close 1001, clients reconnect), so it is slow and one pod at a time.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: imutwin
  labels:
    app.kubernetes.io/name: imutwin
    app.kubernetes.io/component: api
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: imutwin
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
      policies:
        - type: Pods
          value: 1
          periodSeconds: 120
