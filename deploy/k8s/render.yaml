# render: contour views of models (pyrender on EGL; Mesa's software driver without a GPU).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: render
  labels: {app.kubernetes.io/name: render, app.kubernetes.io/part-of: cloudsketch}
spec:
  # no replicas: the HorizontalPodAutoscaler (autoscaling.yaml) sets them
  selector:
    matchLabels: {app.kubernetes.io/name: render}
  template:
    metadata:
      labels: {app.kubernetes.io/name: render, app.kubernetes.io/part-of: cloudsketch}
      # Prometheus's pod discovery scrapes /metrics here (services/core/metrics.py)
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9451", prometheus.io/path: /metrics}
    spec:
      automountServiceAccountToken: false  # no Kubernetes API calls
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      terminationGracePeriodSeconds: 130  # above the render grace (its longest deadline, 120 s)
      containers:
        - name: render
          image: cloudsketch:0.1.0  # kustomization.yaml: images
          args: ["serve", "render"]
          ports:
            - {name: grpc, containerPort: 50051}
            - {name: metrics, containerPort: 9451}
          env:
            - {name: CLOUDSKETCH_AUTH_SECRET_FILE, value: /data/credentials/auth-secret}
            - {name: CLOUDSKETCH_TLS_CERT_FILE, value: /data/credentials/tls/tls.pem}
            - {name: CLOUDSKETCH_TLS_KEY_FILE, value: /data/credentials/tls/tls.key}
            - {name: CLOUDSKETCH_TLS_CA_FILE, value: /data/credentials/tls/ca.pem}
            - {name: CLOUDSKETCH_TLS_REQUIRE_CLIENT_CERT, value: "true"}
            - {name: CLOUDSKETCH_RENDER_HOST, value: 0.0.0.0}
            - {name: CLOUDSKETCH_RENDER_PORT, value: "50051"}
            - {name: CLOUDSKETCH_RENDER_MODEL_DIR, value: /data/models}
            - {name: CLOUDSKETCH_RENDER_RENDERER, value: raycast}  # pyrender on a GPU node
            - {name: CLOUDSKETCH_RENDER_PLATFORM, value: egl}
          startupProbe:
            exec: {command: ["python", "/app/deploy/healthcheck.py", "127.0.0.1:50051"]}
            timeoutSeconds: 5
            periodSeconds: 5
            failureThreshold: 6
          readinessProbe:
            exec: {command: ["python", "/app/deploy/healthcheck.py", "127.0.0.1:50051"]}
            timeoutSeconds: 5
            periodSeconds: 10
          livenessProbe:
            exec: {command: ["python", "/app/deploy/healthcheck.py", "127.0.0.1:50051"]}
            timeoutSeconds: 5
            periodSeconds: 20
            failureThreshold: 3
          resources:
            requests: {cpu: 500m, memory: 768Mi}
            limits: {cpu: "2", memory: 2Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: tmp, mountPath: /tmp}  # the root filesystem is read-only
            - {name: cache, mountPath: /home/cloudsketch/.cache}  # Mesa's shader cache, torch
            - {name: models, mountPath: /data/models, readOnly: true}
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
---
apiVersion: v1
kind: Service
metadata:
  name: render
  labels: {app.kubernetes.io/name: render, app.kubernetes.io/part-of: cloudsketch}
spec:
  clusterIP: None  # headless: DNS names every ready pod, for gRPC's round_robin
  selector: {app.kubernetes.io/name: render}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc}
