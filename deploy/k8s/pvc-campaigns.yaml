# Campaign datasets (IMUTWIN_CAMPAIGN_DIR), written by the Dask workers and read by the service
# on any node: ReadWriteMany, so the cluster needs a storage class that offers it (NFS, CephFS,
# EFS, Azure Files, Filestore...): set storageClassName to it. Without one, point
# IMUTWIN_CAMPAIGN_DIR at an object store instead and drop this claim (docs/scaling.md).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: imutwin-campaigns
  labels:
    app.kubernetes.io/name: imutwin
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 50Gi
