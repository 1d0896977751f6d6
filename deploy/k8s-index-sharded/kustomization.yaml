# kubectl apply -k deploy/k8s-index-sharded   (instead of deploy/k8s: the same stack, its index built in shards)
#
# A large database's index: the shards Job (indexed completions) has each pod draw and describe
# its share of the models on the render services (`cloudsketch index build --shard I/N
# --render-server dns:///render:50051`), writing /data/index/shards; the merge Job waits for all
# of them, fits the descriptor, encodes every model into the configured backend (faiss-flat in the
# index volume, or Milvus) and writes /data/index/current, which retrieval's init container waits for.
# Scale the drawing with render's HorizontalPodAutoscaler (autoscaling.yaml) and the shards' parallelism.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../k8s
  - index-shards-job.yaml
  - index-merge-job.yaml
images:  # the base's images apply to its own manifests only: the same image for these Jobs
  - name: cloudsketch
    newName: cloudsketch
    newTag: "0.1.0"  # the version in pyproject.toml, as in ../k8s/kustomization.yaml
patches:
  - patch: |-  # the one-pod build is replaced by the two Jobs
      $patch: delete
      apiVersion: batch/v1
      kind: Job
      metadata:
        name: cloudsketch-index
  - target: {kind: NetworkPolicy, name: render}
    patch: |-  # the shard pods call render too
      - op: add
        path: /spec/ingress/0/from/-
        value:
          podSelector: {matchLabels: {app.kubernetes.io/name: index-shard}}
