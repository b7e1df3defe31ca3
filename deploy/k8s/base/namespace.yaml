# Everything corral runs lives in this namespace. Clients reach the router as
# router.corral.svc.cluster.local (or plain `router` from inside the namespace).
apiVersion: v1
kind: Namespace
metadata:
  name: corral
  labels:
    app.kubernetes.io/name: corral
    # corral's pods run as non-root, read-only, with no capabilities: the restricted profile.
    pod-security.kubernetes.io/enforce: restricted
    pod-security.kubernetes.io/warn: restricted
