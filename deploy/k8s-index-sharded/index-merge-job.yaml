# Waits until every shard of index-shards-job.yaml is written, fits the descriptor on at most
# [retrieval] fit_models (500) of their models (galif-bof's vocabulary, the network of galif-cnn),
# encodes every model into the backend, read one at a time, and writes /data/index/current
# (retrieval's init container waits for its manifest).
apiVersion: batch/v1
kind: Job
metadata:
  name: cloudsketch-index-merge
  labels: {app.kubernetes.io/name: index-merge, app.kubernetes.io/part-of: cloudsketch}
spec:
  backoffLimit: 2
  template:
    metadata:
      labels: {app.kubernetes.io/name: index-merge, app.kubernetes.io/part-of: cloudsketch}
    spec:
      restartPolicy: Never
      automountServiceAccountToken: false  # no Kubernetes API calls
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: merge
          image: cloudsketch:0.1.0  # kustomization.yaml: images
          args:
            - index
            - merge
            - --shards=/data/index/shards
            - --out=/data/index/current
            - --wait=86400  # the shards' pods may queue for nodes
            - --quiet
          env:
            # faiss-flat keeps the vectors in the index volume; milvus in a Milvus server (deploy/README.md)
            - {name: CLOUDSKETCH_RETRIEVAL_BACKEND, value: faiss-flat}
            - {name: CLOUDSKETCH_MILVUS_URI, value: "http://milvus:19530"}
          resources:  # holds the fit's models' descriptor inputs (about 9 MB a model with galif-cnn) and trains on all cores
            requests: {cpu: "2", memory: 8Gi}
            limits: {cpu: "4", memory: 16Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: tmp, mountPath: /tmp}  # the root filesystem is read-only
            - {name: cache, mountPath: /home/cloudsketch/.cache}  # torch
            - {name: index, mountPath: /data/index}
      volumes:
        - {name: tmp, emptyDir: {sizeLimit: 1Gi}}
        - {name: cache, emptyDir: {sizeLimit: 512Mi}}
        - name: index
          persistentVolumeClaim: {claimName: cloudsketch-index}
