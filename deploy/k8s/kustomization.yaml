# kubectl apply -k deploy/k8s   (push the image first and set its name here: images: [...])
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - storage.yaml
  - redis.yaml
  - index-job.yaml
  - render.yaml
  - retrieval.yaml
  - align.yaml
  - session.yaml
