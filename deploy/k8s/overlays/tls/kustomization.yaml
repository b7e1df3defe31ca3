# The base with Zenoh over mutual TLS (components/tls):
#   deploy/tls/gen-certs.sh deploy/k8s/components/tls/certs \
#     --router-name router.corral.svc.cluster.local coordinator archiver gateway worker-w1 worker-w2
#   kubectl apply -k deploy/k8s/overlays/tls
# Pods read certificates at start: after new ones, `kubectl -n corral rollout restart` the roles.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
components:
  - ../../components/tls
