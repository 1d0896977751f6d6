# The model store and the sketch index. ReadWriteMany: render, align and session read the
# models from their own pods while retrieval (AddModels) and the index Job write; with a
# ReadWriteOnce class, run everything on one node or give each a copy.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: cloudsketch-models
  labels: {app.kubernetes.io/part-of: cloudsketch}
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 10Gi
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: cloudsketch-index
  labels: {app.kubernetes.io/part-of: cloudsketch}
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 5Gi
