# Datasets (folders with a meta.json each), read by the coordinator, every worker and the
# gateway: ReadOnlyMany, e.g. NFS or a cloud file store, filled once. The gateway's flight-path
# database and offline renders: ReadWriteOnce.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: rendasunder-datasets
spec:
  accessModes: [ReadOnlyMany]
  resources:
    requests:
      storage: 100Gi
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: rendasunder-gateway-state
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 20Gi
