# One-shot: builds the index into the index volume when it holds none (deploy/init-index.sh);
# retrieval's init container waits for it.
apiVersion: batch/v1
kind: Job
metadata:
  name: cloudsketch-index
  labels: {app.kubernetes.io/name: index, app.kubernetes.io/part-of: cloudsketch}
spec:
  backoffLimit: 2
  template:
    metadata:
      labels: {app.kubernetes.io/name: index, app.kubernetes.io/part-of: cloudsketch}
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
        - name: index
          image: cloudsketch:0.1.0  # kustomization.yaml: images
          command: ["/app/deploy/init-index.sh"]
          env:
            - {name: CLOUDSKETCH_RETRIEVAL_MODEL_DIR, value: /data/models}
            - {name: CLOUDSKETCH_RETRIEVAL_INDEX_DIR, value: /data/index/current}
            # faiss-flat keeps the vectors in the index volume; milvus in a Milvus server (its Helm chart's
            # release `milvus`, deploy/README.md), shared by every replica.
            - {name: CLOUDSKETCH_RETRIEVAL_BACKEND, value: faiss-flat}
            - {name: CLOUDSKETCH_MILVUS_URI, value: "http://milvus:19530"}
            - {name: CLOUDSKETCH_RENDER_RENDERER, value: raycast}  # pyrender on a GPU node
            - {name: CLOUDSKETCH_RENDER_PLATFORM, value: egl}
            - {name: SEED_DEMO_MODELS, value: "1"}
          resources:  # renders every model's views in this one process
            requests: {cpu: "1", memory: 2Gi}
            limits: {cpu: "2", memory: 4Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: tmp, mountPath: /tmp}  # the root filesystem is read-only
            - {name: cache, mountPath: /home/cloudsketch/.cache}  # Mesa's shader cache, torch
            - {name: models, mountPath: /data/models}
            - {name: index, mountPath: /data/index}
      volumes:
        - {name: tmp, emptyDir: {sizeLimit: 1Gi}}
        - {name: cache, emptyDir: {sizeLimit: 512Mi}}
        - name: models
          persistentVolumeClaim: {claimName: cloudsketch-models}
        - name: index
          persistentVolumeClaim: {claimName: cloudsketch-index}
