# The imutwin service: IMUTWIN_WORKERS processes per pod (configmap-settings.yaml), replicas set by
# the HorizontalPodAutoscaler (hpa.yaml). Non-root (the image's uid 10001), read-only root; what
# must be writable is an emptyDir: /tmp, and numba's cache (NUMBA_CACHE_DIR in the Dockerfile), which
# the init container fills from the image (compiled at build time) so nothing compiles at start.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: imutwin
  labels:
    app.kubernetes.io/name: imutwin
    app.kubernetes.io/component: api
spec:
  selector:
    matchLabels:
      app.kubernetes.io/name: imutwin
      app.kubernetes.io/component: api
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: imutwin
        app.kubernetes.io/component: api
    spec:
      automountServiceAccountToken: false
      # > preStop sleep (5) + IMUTWIN_SHUTDOWN_GRACE_S (10) + the server's hard-exit margin (5):
      # streams end with close 1001, running batches get the grace period, then the pod is killed
      terminationGracePeriodSeconds: 30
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
        - name: imutwin
          image: imutwin
          ports:
            - name: http
              containerPort: 8000
          envFrom:
            - configMapRef:
                name: imutwin-settings
          volumeMounts:
            - name: tmp
              mountPath: /tmp
            - name: numba-cache
              mountPath: /var/cache/imutwin-numba
            - name: campaigns
              mountPath: /var/lib/imutwin/campaigns
            - name: api-keys
              mountPath: /run/imutwin/keys
              readOnly: true
          # a process that started (compiled kernels load from the cache in ~1 s; a CPU the cache was
          # not built for recompiles, ~10 s per worker process)
          startupProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 2
            failureThreshold: 30
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          # 503 while starting and from SIGTERM on: the pod leaves the Service before it stops accepting
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 2
          lifecycle:
            preStop:
              sleep:
                seconds: 5
          # CPU: one core per worker process (IMUTWIN_WORKERS); requests == limits, so no CFS throttling
          # surprises for streams' deadlines. Memory: each worker's streams, plus its running batches
          # (worst case IMUTWIN_MAX_CONCURRENT_BATCHES x IMUTWIN_MAX_JSON_BATCH_BYTES); docs/scaling.md.
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              cpu: "2"
              memory: 4Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 512Mi
        - name: numba-cache
          emptyDir:
            sizeLimit: 256Mi
        - name: campaigns
          persistentVolumeClaim:
            claimName: imutwin-campaigns
        - name: api-keys
          secret:
            secretName: imutwin-api-keys
