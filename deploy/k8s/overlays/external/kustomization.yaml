# The base plus a LoadBalancer Service for the router (components/external-router):
#   kubectl apply -k deploy/k8s/overlays/external
# Plain tcp/: for a lab network. Anywhere else combine it with TLS, e.g. an overlay of your own:
#   resources: [../tls]
#   components: [../../components/external-router]
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
components:
  - ../../components/external-router
