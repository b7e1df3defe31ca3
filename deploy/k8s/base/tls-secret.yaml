# PLACEHOLDER for Zenoh over mutual TLS. Empty here, so every role runs over plain tcp/ inside
# the cluster. It holds deploy/tls/gen-certs.sh output under the same names, and every pod
# mounts only its own entries at /etc/corral/tls (optional, so the empty placeholder mounts
# nothing), which is what `--tls-dir /etc/corral/tls` reads:
#
#   ca.pem                               the certificate authority
#   <identity>.pem, <identity>-key.pem   a role's certificate and key, common name <identity>
#
# for <identity> in router, coordinator, archiver, gateway and worker-<id> for each worker (the
# common name is the identity the router's access control matches). components/tls (used by
# overlays/tls) fills it from components/tls/certs/, replaces the scalable workers with one per
# worker identity, and switches every role to tls/ endpoints with --tls-dir; README.md.
apiVersion: v1
kind: Secret
metadata:
  name: corral-tls
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
type: Opaque
