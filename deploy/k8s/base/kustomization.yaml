# The base: every role, plain tcp/ inside the cluster. Applied through ../kustomization.yaml
# (kubectl apply -k deploy/k8s); the overlays in ../overlays build on it.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

namespace: corral

resources:
  - namespace.yaml
  - network-policy.yaml
  - tls-secret.yaml
  - router.yaml
  - coordinator.yaml
  - archiver.yaml
  - worker.yaml
  - gateway.yaml

# Config files, not YAML: edit them as files. No name suffix, so a change of configuration does
# not restart every worker by itself (an emptyDir spool goes with its pod): roll the roles that
# need it with `kubectl -n corral rollout restart ...` (README.md).
configMapGenerator:
  - name: corral-config
    files:
      - config/corral.toml
      - config/plan.toml
    options:
      disableNameSuffixHash: true
      labels:
        app.kubernetes.io/name: corral

secretGenerator:
  - name: corral-operators
    files:
      - secrets/coordinator.toml
    options:
      disableNameSuffixHash: true
      labels:
        app.kubernetes.io/name: corral

# With a registry: point every pod at your image here, e.g.
#   images:
#     - name: corral
#       newName: registry.example.com/corral
#       newTag: "0.1.0"
# (then set imagePullPolicy as you like; check.py accepts any image named corral).
