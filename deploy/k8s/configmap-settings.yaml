# The service's settings (every IMUTWIN_* variable: docs/api.md, "Settings" and "Limits and
# security"). Limits are per service replica (docs/scaling.md).
apiVersion: v1
kind: ConfigMap
metadata:
  name: imutwin-settings
  labels:
    app.kubernetes.io/name: imutwin
data:
  IMUTWIN_WORKERS: "2"                 # worker processes per pod: the pod's CPU request (deployment.yaml)
  IMUTWIN_DASK_SCHEDULER: tcp://dask-scheduler:8786
  IMUTWIN_CAMPAIGN_DIR: /var/lib/imutwin/campaigns
  IMUTWIN_API_KEYS_FILE: /run/imutwin/keys/keys.txt
  IMUTWIN_SHUTDOWN_GRACE_S: "10"       # terminationGracePeriodSeconds must exceed it (deployment.yaml)
  IMUTWIN_LOG_LEVEL: info
