# Only the router and the gateway accept connections; every other role only dials the router.
# (Enforced where the cluster's network plugin implements NetworkPolicy; harmless elsewhere.)
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: default-deny-ingress
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
spec:
  podSelector: {}
  policyTypes: ["Ingress"]
---
# Zenoh: from anywhere the router Service (or the external-router component) is reachable.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: router-ingress
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: router
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: corral
      app.kubernetes.io/component: router
  policyTypes: ["Ingress"]
  ingress:
    - ports:
        - port: 7447
          protocol: TCP
---
# The web teleop page: from anywhere (an Ingress controller, port-forward).
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: gateway-ingress
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: gateway
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: corral
      app.kubernetes.io/component: gateway
  policyTypes: ["Ingress"]
  ingress:
    - ports:
        - port: 8090
          protocol: TCP
---
# The coordinator's dashboard: from pods of this namespace only (and port-forward).
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: coordinator-dashboard
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: coordinator
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: corral
      app.kubernetes.io/component: coordinator
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector: {}
      ports:
        - port: 8080
          protocol: TCP
