apiVersion: v1
kind: Service
metadata:
  name: dask-scheduler
  labels:
    app.kubernetes.io/name: imutwin
    app.kubernetes.io/component: dask-scheduler
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: imutwin
    app.kubernetes.io/component: dask-scheduler
  ports:
    - name: tcp-comm
      port: 8786
      targetPort: tcp-comm
    - name: http-dashboard
      port: 8787
      targetPort: http-dashboard
