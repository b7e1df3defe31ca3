# corral on Kubernetes:  kubectl apply -k deploy/k8s   (the base: plain tcp/ inside the cluster)
# Variants (each builds on base/):
#   kubectl apply -k deploy/k8s/overlays/tls               Zenoh over mutual TLS
#   kubectl apply -k deploy/k8s/overlays/external          the router reachable from outside
#   kubectl apply -k deploy/k8s/overlays/durable-workers   worker spools on PersistentVolumeClaims
# Validate with:  python3 deploy/k8s/check.py   (README.md)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - base
