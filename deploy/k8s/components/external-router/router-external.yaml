# A LoadBalancer in front of the one router pod. Anyone who can reach this address can talk
# Zenoh to the router: outside a lab network use it with the tls overlay (mutual TLS and the
# router's access control) and narrow loadBalancerSourceRanges to your operators' networks.
apiVersion: v1
kind: Service
metadata:
  name: router-external
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: router
spec:
  type: LoadBalancer
  # Keep the client's source address (for the router's logs and access control by address).
  externalTrafficPolicy: Local
  # loadBalancerSourceRanges: ["203.0.113.0/24"]
  selector:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: router
  ports:
    - name: zenoh
      port: 7447
      targetPort: zenoh
      protocol: TCP
# Without a load balancer (bare metal, kind, minikube): a NodePort instead; clients connect to
# tcp/<any node's address>:30747.
#   spec:
#     type: NodePort
#     selector: {app.kubernetes.io/name: corral, app.kubernetes.io/component: router}
#     ports:
#       - {name: zenoh, port: 7447, targetPort: zenoh, nodePort: 30747, protocol: TCP}
