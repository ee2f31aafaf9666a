# The Dask scheduler for campaigns (IMUTWIN_DASK_SCHEDULER=tcp://dask-scheduler:8786), from the
# service's own image so every Dask version matches. One replica, replaced rather than rolled
# (two schedulers would split the workers). /health is served on the dashboard port.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: dask-scheduler
  labels:
    app.kubernetes.io/name: imutwin
    app.kubernetes.io/component: dask-scheduler
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: imutwin
      app.kubernetes.io/component: dask-scheduler
  template:
    metadata:
      labels:
        app.kubernetes.io/name: imutwin
        app.kubernetes.io/component: dask-scheduler
    spec:
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: scheduler
          image: imutwin
          command: ["dask", "scheduler", "--port", "8786", "--dashboard-address", ":8787"]
          ports:
            - name: tcp-comm
              containerPort: 8786
            - name: http-dashboard
              containerPort: 8787
          livenessProbe:
            httpGet:
              path: /health
              port: http-dashboard
            periodSeconds: 10
            timeoutSeconds: 3
          readinessProbe:
            httpGet:
              path: /health
              port: http-dashboard
            periodSeconds: 5
            timeoutSeconds: 3
          volumeMounts:
            - name: tmp
              mountPath: /tmp
            # numba needs a writable cache to import sim_core's kernels (a task graph that names
            # them is unpickled here); the scheduler runs none, so an empty one will do
            - name: numba-cache
              mountPath: /var/cache/imutwin-numba
          resources:
            requests:
              cpu: 500m
              memory: 512Mi
            limits:
              cpu: "1"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
        - name: numba-cache
          emptyDir:
            sizeLimit: 256Mi
