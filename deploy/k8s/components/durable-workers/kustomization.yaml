# Workers whose spool survives the pod: a StatefulSet (worker-0, worker-1, …) with one
# PersistentVolumeClaim per worker, instead of the Deployment with an emptyDir. A worker that
# is restarted, rescheduled or scaled back up keeps its id and so its spool, and delivers every
# episode it had not yet handed to the archiver. The price: a volume per worker, and a
# scaled-down worker's undelivered episodes wait on its claim until that ordinal comes back
# (`kubectl -n corral scale statefulset/worker --replicas=N`).
# Used by overlays/durable-workers; add it to your own overlay with
#   components: [../../components/durable-workers]
apiVersion: kustomize.config.k8s.io/v1alpha1
kind: Component
resources:
  - worker-statefulset.yaml
patches:
  # The Deployment goes; the StatefulSet above takes its name, labels and HPA.
  - target:
      group: apps
      version: v1
      kind: Deployment
      name: worker
    patch: |-
      $patch: delete
      apiVersion: apps/v1
      kind: Deployment
      metadata:
        name: worker
  - target:
      group: autoscaling
      version: v2
      kind: HorizontalPodAutoscaler
      name: worker
    patch: |-
      - op: replace
        path: /spec/scaleTargetRef/kind
        value: StatefulSet
