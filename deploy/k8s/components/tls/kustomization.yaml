# Zenoh over mutual TLS for every role, and the router's access control: fills the Secret
# corral-tls (the placeholder of base/tls-secret.yaml) from certs/, made by
# deploy/tls/gen-certs.sh (README.md):
#   deploy/tls/gen-certs.sh deploy/k8s/components/tls/certs \
#     --router-name router.corral.svc.cluster.local coordinator archiver worker gateway
# and switches every role to tls/ endpoints with `--tls-dir /etc/corral/tls`: each pod mounts
# only the CA and its own certificate and key there, and its certificate's common name is its
# identity. The router also gets `--access-control`, with the operator ids of the coordinator's
# registry (it mounts secrets/coordinator.toml for them): an operator's client may use only its
# own sessions' keys, and only the coordinator and the archiver may hold their roles.
# Used by overlays/tls; add it to your own overlay with
#   components: [../../components/tls]
# after components/durable-workers when you use both (the worker patch then finds the
# StatefulSet).
apiVersion: kustomize.config.k8s.io/v1alpha1
kind: Component

secretGenerator:
  - name: corral-tls
    namespace: corral
    behavior: replace
    files:
      - certs/ca.pem
      - certs/router.pem
      - certs/router-key.pem
      - certs/coordinator.pem
      - certs/coordinator-key.pem
      - certs/archiver.pem
      - certs/archiver-key.pem
      - certs/worker.pem
      - certs/worker-key.pem
      - certs/gateway.pem
      - certs/gateway-key.pem
    options:
      disableNameSuffixHash: true
      labels:
        app.kubernetes.io/name: corral

# Each patch first tests that the argument it rewrites is the tcp/ endpoint of the base, so a
# change of the base's arguments fails the build instead of leaving a role on tcp/.
patches:
  - target:
      group: apps
      kind: Deployment
      name: router
    patch: |-
      - op: test
        path: /spec/template/spec/containers/0/args/2
        value: tcp/0.0.0.0:7447
      - op: replace
        path: /spec/template/spec/containers/0/args/2
        value: tls/0.0.0.0:7447
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-dir
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: /etc/corral/tls
      # The operator ids come from the coordinator's registry.
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --access-control
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --config
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: /etc/corral/config/coordinator.toml
      - op: add
        path: /spec/template/spec/volumes/-
        value:
          name: config
          secret:
            secretName: corral-operators
            defaultMode: 0440
            items:
              - { key: coordinator.toml, path: coordinator.toml }
      - op: add
        path: /spec/template/spec/containers/0/volumeMounts/-
        value: { name: config, mountPath: /etc/corral/config, readOnly: true }
      # The probe joins the bus as this role, with its certificate.
      - op: test
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/4
        value: tcp/127.0.0.1:7447
      - op: replace
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/4
        value: tls/127.0.0.1:7447
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: --tls-dir
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: /etc/corral/tls
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: --identity
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: router
  - target:
      group: apps
      kind: StatefulSet
      name: coordinator
    patch: |-
      - op: test
        path: /spec/template/spec/containers/0/args/4
        value: tcp/router.corral.svc.cluster.local:7447
      - op: replace
        path: /spec/template/spec/containers/0/args/4
        value: tls/router.corral.svc.cluster.local:7447
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-dir
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: /etc/corral/tls
      # The probe joins the bus as this role, with its certificate.
      - op: test
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/4
        value: tcp/router.corral.svc.cluster.local:7447
      - op: replace
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/4
        value: tls/router.corral.svc.cluster.local:7447
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: --tls-dir
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: /etc/corral/tls
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: --identity
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: coordinator
  - target:
      group: apps
      kind: StatefulSet
      name: archiver
    patch: |-
      - op: test
        path: /spec/template/spec/containers/0/args/4
        value: tcp/router.corral.svc.cluster.local:7447
      - op: replace
        path: /spec/template/spec/containers/0/args/4
        value: tls/router.corral.svc.cluster.local:7447
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-dir
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: /etc/corral/tls
      # The probe joins the bus as this role, with its certificate.
      - op: test
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/4
        value: tcp/router.corral.svc.cluster.local:7447
      - op: replace
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/4
        value: tls/router.corral.svc.cluster.local:7447
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: --tls-dir
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: /etc/corral/tls
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: --identity
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: archiver
  - target:
      # The Deployment of the base or the StatefulSet of components/durable-workers.
      group: apps
      labelSelector: app.kubernetes.io/component=worker
    patch: |-
      - op: test
        path: /spec/template/spec/containers/0/args/4
        value: tcp/router.corral.svc.cluster.local:7447
      - op: replace
        path: /spec/template/spec/containers/0/args/4
        value: tls/router.corral.svc.cluster.local:7447
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-dir
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: /etc/corral/tls
      # The probe joins the bus as this role, with its certificate.
      - op: test
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/4
        value: tcp/router.corral.svc.cluster.local:7447
      - op: replace
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/4
        value: tls/router.corral.svc.cluster.local:7447
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: --tls-dir
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: /etc/corral/tls
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: --identity
      - op: add
        path: /spec/template/spec/containers/0/readinessProbe/exec/command/-
        value: worker
  - target:
      group: apps
      kind: Deployment
      name: gateway
    patch: |-
      - op: test
        path: /spec/template/spec/containers/0/args/4
        value: tcp/router.corral.svc.cluster.local:7447
      - op: replace
        path: /spec/template/spec/containers/0/args/4
        value: tls/router.corral.svc.cluster.local:7447
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-dir
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: /etc/corral/tls
