# The router reachable from outside the cluster: operators' teleop clients and bots, Python
# clients, workers on machines outside the cluster, connect to tcp/<EXTERNAL-IP>:7447 (tls/
# with the tls overlay). In-cluster roles keep using the ClusterIP Service `router`.
# Used by overlays/external; add it to your own overlay with
#   components: [../../components/external-router]
apiVersion: kustomize.config.k8s.io/v1alpha1
kind: Component
resources:
  - router-external.yaml
