# The base with workers as a StatefulSet whose spools are PersistentVolumeClaims
# (components/durable-workers):
#   kubectl apply -k deploy/k8s/overlays/durable-workers
# Switching an existing deployment: the Deployment `worker` is not pruned by `kubectl apply`;
# delete it yourself once the StatefulSet's workers run (`kubectl -n corral delete
# deployment/worker`), after its spools have drained.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
components:
  - ../../components/durable-workers
