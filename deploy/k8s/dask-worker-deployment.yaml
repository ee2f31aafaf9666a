# Dask workers for campaigns: the service's image (sim_core and the `campaign` extra), one
# single-threaded worker process per pod and one core each; scale with `kubectl scale` (or the
# replicas here). Each writes its units' Parquet files to the shared campaign volume. A worker
# that dies is restarted by its Nanny (or the pod by Kubernetes) and Dask reruns its tasks.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: dask-worker
  labels:
    app.kubernetes.io/name: imutwin
    app.kubernetes.io/component: dask-worker
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: imutwin
      app.kubernetes.io/component: dask-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: imutwin
        app.kubernetes.io/component: dask-worker
    spec:
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      initContainers:
        - name: numba-cache
          image: imutwin
          command: ["sh", "-c", "cp -a /var/cache/imutwin-numba/. /seed/"]
          volumeMounts:
            - name: numba-cache
              mountPath: /seed
          resources:
            requests:
              cpu: 100m
              memory: 64Mi
            limits:
              memory: 128Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
      containers:
        - name: worker
          image: imutwin
          command: ["dask", "worker", "tcp://dask-scheduler:8786", "--name", "$(POD_NAME)",
                    "--nworkers", "1", "--nthreads", "1", "--memory-limit", "auto",
                    "--local-directory", "/tmp/dask", "--dashboard-address", ":8788"]
          env:
            - name: POD_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
          ports:
            - name: http-dashboard
              containerPort: 8788
          livenessProbe:
            httpGet:
              path: /health
              port: http-dashboard
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 3
          volumeMounts:
            - name: tmp
              mountPath: /tmp
            - name: numba-cache
              mountPath: /var/cache/imutwin-numba
            - name: campaigns
              mountPath: /var/lib/imutwin/campaigns
          # --memory-limit auto: Dask reads this limit and spills/pauses before the kernel kills it
          resources:
            requests:
              cpu: "1"
              memory: 2Gi
            limits:
              cpu: "1"
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 1Gi
        - name: numba-cache
          emptyDir:
            sizeLimit: 256Mi
        - name: campaigns
          persistentVolumeClaim:
            claimName: imutwin-campaigns
