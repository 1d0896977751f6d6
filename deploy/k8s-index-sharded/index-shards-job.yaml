# Shard I of N (I = the pod's completion index) draws and describes models I, I+N, I+2N, ... of the
# model store on the render services and writes /data/index/shards/shard-I-of-N.{json,pb}. A pod
# that fails is retried by itself; one that finds its shard's files rewrites them whole.
apiVersion: batch/v1
kind: Job
metadata:
  name: cloudsketch-index-shards
  labels: {app.kubernetes.io/name: index-shard, app.kubernetes.io/part-of: cloudsketch}
spec:
  completionMode: Indexed
  completions: 8  # N: the same number as in --shard below
  parallelism: 8
  backoffLimitPerIndex: 2
  maxFailedIndexes: 0  # any shard failing for good fails the Job: the merge would wait in vain
  template:
    metadata:
      labels: {app.kubernetes.io/name: index-shard, app.kubernetes.io/part-of: cloudsketch}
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
        - name: shard
          image: cloudsketch:0.1.0  # kustomization.yaml: images
          args:
            - index
            - build
            - --models=/data/models
            - --out=/data/index/shards
            - --shard=$(SHARD_INDEX)/8
            - --render-server=dns:///render:50051  # every render pod (headless Service, round_robin)
            - --quiet
          env:
            - name: SHARD_INDEX
              valueFrom:
                fieldRef: {fieldPath: "metadata.annotations['batch.kubernetes.io/job-completion-index']"}
            # The build calls render as a service does: a token signed with the deployment's
            # secret, and the services' client certificate (render requires mTLS).
            - {name: CLOUDSKETCH_AUTH_SECRET_FILE, value: /data/credentials/auth-secret}
            - {name: CLOUDSKETCH_TLS_CERT_FILE, value: /data/credentials/tls/tls.pem}
            - {name: CLOUDSKETCH_TLS_KEY_FILE, value: /data/credentials/tls/tls.key}
            - {name: CLOUDSKETCH_TLS_CA_FILE, value: /data/credentials/tls/ca.pem}
            - {name: CLOUDSKETCH_RETRIEVAL_MODEL_DIR, value: /data/models}
          # Waits on render and writes each model's descriptor inputs (about 9 MB with galif-cnn) as it comes.
          resources:
            requests: {cpu: 250m, memory: 512Mi}
            limits: {cpu: "1", memory: 2Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: tmp, mountPath: /tmp}  # the root filesystem is read-only
            - {name: cache, mountPath: /home/cloudsketch/.cache}
            - {name: models, mountPath: /data/models, readOnly: true}
            - {name: index, mountPath: /data/index}
            - {name: credentials, mountPath: /data/credentials, readOnly: true}
      volumes:
        - {name: tmp, emptyDir: {sizeLimit: 1Gi}}
        - {name: cache, emptyDir: {sizeLimit: 512Mi}}
        - name: credentials  # the auth secret and TLS files (kustomization.yaml's secretGenerator)
          secret:
            secretName: cloudsketch-credentials
            defaultMode: 0440  # readable by the pod's fsGroup
            items:
              - {key: auth-secret, path: auth-secret}
              - {key: ca.pem, path: tls/ca.pem}
              - {key: tls.pem, path: tls/tls.pem}
              - {key: tls.key, path: tls/tls.key}
        - name: models
          persistentVolumeClaim: {claimName: cloudsketch-models}
        - name: index
          persistentVolumeClaim: {claimName: cloudsketch-index}
