# RendAsunder on Kubernetes: `kubectl apply -k deploy/k8s` (edit the values below, or overlay
# this directory with your own kustomization: worker count, threads, memory budget, image tags).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: rendasunder
resources:
  - namespace.yaml
  - storage.yaml
  - coordinator.yaml
  - workers.yaml
  - gateway.yaml
images:
  - name: rendasunder/cluster
    newTag: latest
  - name: rendasunder/gateway
    newTag: latest
replicas:
  - name: rendasunder-worker
    count: 4
