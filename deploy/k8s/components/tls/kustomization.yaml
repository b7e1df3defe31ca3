# Zenoh over mutual TLS for every role, and the router's access control: fills the Secret
# corral-tls (the placeholder of base/tls-secret.yaml) from certs/, made by
# deploy/tls/gen-certs.sh (README.md):
#   deploy/tls/gen-certs.sh deploy/k8s/components/tls/certs \
#     --router-name router.corral.svc.cluster.local coordinator archiver gateway worker-w1 worker-w2
# and switches every role to tls/ endpoints with `--tls-dir /etc/corral/tls`: each pod mounts
# only the CA and its own certificate and key there, and its certificate's common name is its
# identity. Each worker has a certificate of its own, so the scalable workers of the base (or
# of components/durable-workers) are replaced by one StatefulSet per worker identity
# (workers.yaml: worker-w1 and worker-w2). The router also gets `--access-control`, with the
# operator ids of the coordinator's registry (it mounts secrets/coordinator.toml for them) and
# the worker ids of workers.yaml (`--acl-worker`): an allow-list per identity, so an operator's
# client may use only its own sessions' keys, a worker only its own control key, and only the
# coordinator and the archiver may hold their roles. Every link being tls/, the base's
# CORRAL_INSECURE is switched off.
# Used by overlays/tls; add it to your own overlay with
#   components: [../../components/tls]
# (after components/durable-workers when you use both: it removes that StatefulSet too).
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
      - certs/worker-w1.pem
      - certs/worker-w1-key.pem
      - certs/worker-w2.pem
      - certs/worker-w2-key.pem
      - certs/gateway.pem
      - certs/gateway-key.pem
    options:
      disableNameSuffixHash: true
      labels:
        app.kubernetes.io/name: corral

resources:
  - workers.yaml

# Each patch first tests that the argument it rewrites is the tcp/ endpoint of the base, so a
# change of the base's arguments fails the build instead of leaving a role on tcp/.
patches:
  - target:
      group: apps
      kind: Deployment
      name: router
    patch: |-
      # Every link is tls/: no plain link is allowed (the base's CORRAL_INSECURE).
      - op: test
        path: /spec/template/spec/containers/0/env/0/name
        value: CORRAL_INSECURE
      - op: replace
        path: /spec/template/spec/containers/0/env/0/value
        value: "false"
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
      # The operator ids come from the coordinator's registry, the worker ids from workers.yaml.
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --access-control
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --acl-worker
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: w1,w2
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
      # Every link is tls/: no plain link is allowed (the base's CORRAL_INSECURE).
      - op: test
        path: /spec/template/spec/containers/0/env/0/name
        value: CORRAL_INSECURE
      - op: replace
        path: /spec/template/spec/containers/0/env/0/value
        value: "false"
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
      # Every link is tls/: no plain link is allowed (the base's CORRAL_INSECURE).
      - op: test
        path: /spec/template/spec/containers/0/env/0/name
        value: CORRAL_INSECURE
      - op: replace
        path: /spec/template/spec/containers/0/env/0/value
        value: "false"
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
  # The scalable workers go (workers.yaml has one StatefulSet per worker identity), with their
  # autoscaler. Each target selects nothing when its workload is not in the set.
  - target:
      group: apps
      kind: Deployment
      name: worker
    patch: |-
      $patch: delete
      apiVersion: apps/v1
      kind: Deployment
      metadata:
        name: worker
  - target:
      group: apps
      kind: StatefulSet
      name: worker
    patch: |-
      $patch: delete
      apiVersion: apps/v1
      kind: StatefulSet
      metadata:
        name: worker
  - target:
      group: autoscaling
      kind: HorizontalPodAutoscaler
      name: worker
    patch: |-
      $patch: delete
      apiVersion: autoscaling/v2
      kind: HorizontalPodAutoscaler
      metadata:
        name: worker
  - target:
      group: apps
      kind: Deployment
      name: gateway
    patch: |-
      # Every link is tls/: no plain link is allowed (the base's CORRAL_INSECURE).
      - op: test
        path: /spec/template/spec/containers/0/env/0/name
        value: CORRAL_INSECURE
      - op: replace
        path: /spec/template/spec/containers/0/env/0/value
        value: "false"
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
