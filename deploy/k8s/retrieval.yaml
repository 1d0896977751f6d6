# retrieval: sketch search over the index; AddModels writes the model store and the index.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: retrieval
  labels: {app.kubernetes.io/name: retrieval, app.kubernetes.io/part-of: cloudsketch}
spec:
  replicas: 1  # AddModels updates the index of the replica it reaches only
  selector:
    matchLabels: {app.kubernetes.io/name: retrieval}
  template:
    metadata:
      labels: {app.kubernetes.io/name: retrieval, app.kubernetes.io/part-of: cloudsketch}
      # Prometheus's pod discovery scrapes /metrics here (services/core/metrics.py)
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9452", prometheus.io/path: /metrics}
    spec:
      automountServiceAccountToken: false  # no Kubernetes API calls
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      terminationGracePeriodSeconds: 40  # above the service's grace (its longest deadline, 30 s)
      initContainers:
        - name: wait-for-index  # the cloudsketch-index Job writes it
          image: cloudsketch:0.1.0  # kustomization.yaml: images
          command: ["sh", "-c", "until [ -f /data/index/current/manifest.json ]; do echo waiting for the index; sleep 5; done"]
          resources:
            requests: {cpu: 10m, memory: 16Mi}
            limits: {cpu: 100m, memory: 64Mi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: index, mountPath: /data/index, readOnly: true}
      containers:
        - name: retrieval
          image: cloudsketch:0.1.0  # kustomization.yaml: images
          args: ["serve", "retrieval"]
          ports:
            - {name: grpc, containerPort: 50052}
            - {name: metrics, containerPort: 9452}
          env:
            - {name: CLOUDSKETCH_AUTH_SECRET_FILE, value: /data/credentials/auth-secret}
            - {name: CLOUDSKETCH_TLS_CERT_FILE, value: /data/credentials/tls/tls.pem}
            - {name: CLOUDSKETCH_TLS_KEY_FILE, value: /data/credentials/tls/tls.key}
            - {name: CLOUDSKETCH_TLS_CA_FILE, value: /data/credentials/tls/ca.pem}
            - {name: CLOUDSKETCH_TLS_REQUIRE_CLIENT_CERT, value: "true"}
            - {name: CLOUDSKETCH_RETRIEVAL_HOST, value: 0.0.0.0}
            - {name: CLOUDSKETCH_RETRIEVAL_PORT, value: "50052"}
            - {name: CLOUDSKETCH_RETRIEVAL_MODEL_DIR, value: /data/models}
            - {name: CLOUDSKETCH_RETRIEVAL_INDEX_DIR, value: /data/index/current}
            # faiss-flat keeps the vectors in the index volume; milvus in a Milvus server (its Helm chart's
            # release `milvus`, deploy/README.md), shared by every replica.
            - {name: CLOUDSKETCH_RETRIEVAL_BACKEND, value: faiss-flat}
            - {name: CLOUDSKETCH_MILVUS_URI, value: "http://milvus:19530"}
            - {name: CLOUDSKETCH_RETRIEVAL_RENDER_ADDRESS, value: "dns:///render:50051"}
          startupProbe:
            exec: {command: ["python", "/app/deploy/healthcheck.py", "127.0.0.1:50052"]}
            timeoutSeconds: 5
            periodSeconds: 5
            failureThreshold: 12
          readinessProbe:
            exec: {command: ["python", "/app/deploy/healthcheck.py", "127.0.0.1:50052"]}
            timeoutSeconds: 5
            periodSeconds: 10
          livenessProbe:
            exec: {command: ["python", "/app/deploy/healthcheck.py", "127.0.0.1:50052"]}
            timeoutSeconds: 5
            periodSeconds: 20
            failureThreshold: 3
          resources:
            requests: {cpu: 250m, memory: 1Gi}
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
---
apiVersion: v1
kind: Service
metadata:
  name: retrieval
  labels: {app.kubernetes.io/name: retrieval, app.kubernetes.io/part-of: cloudsketch}
spec:
  clusterIP: None  # headless: DNS names every ready pod, for gRPC's round_robin
  selector: {app.kubernetes.io/name: retrieval}
  ports:
    - {name: grpc, port: 50052, targetPort: grpc}
