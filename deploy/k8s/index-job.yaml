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
      securityContext: {runAsNonRoot: true, runAsUser: 10001, fsGroup: 10001}
      containers:
        - name: index
          image: cloudsketch:local
          command: ["/app/deploy/init-index.sh"]
          env:
            - {name: CLOUDSKETCH_RETRIEVAL_MODEL_DIR, value: /data/models}
            - {name: CLOUDSKETCH_RETRIEVAL_INDEX_DIR, value: /data/index/current}
            - {name: CLOUDSKETCH_RENDER_PLATFORM, value: egl}
            - {name: SEED_DEMO_MODELS, value: "1"}
          volumeMounts:
            - {name: models, mountPath: /data/models}
            - {name: index, mountPath: /data/index}
      volumes:
        - name: models
          persistentVolumeClaim: {claimName: cloudsketch-models}
        - name: index
          persistentVolumeClaim: {claimName: cloudsketch-index}
