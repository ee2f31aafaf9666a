# The service's address inside the cluster; put an Ingress or a LoadBalancer in front for clients
# (it terminates TLS and limits request rates: docs/api.md, "Limits and security"). A WebSocket
# stays on the pod it was opened on for its whole life (docs/scaling.md).
apiVersion: v1
kind: Service
metadata:
  name: imutwin
  labels:
    app.kubernetes.io/name: imutwin
    app.kubernetes.io/component: api
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: imutwin
    app.kubernetes.io/component: api
  ports:
    - name: http
      port: 80
      targetPort: http
