# Copy the dataset out of the cluster. The corral image has no shell and no tar, which
# `kubectl cp` needs, so this pod mounts the archiver's dataset claim READ-ONLY in an image that
# has tar, on the archiver's node (a ReadWriteOnce volume attaches to one node at a time):
#
#   kubectl apply -f deploy/k8s/tools/dataset-reader.yaml
#   kubectl -n corral wait --for=condition=Ready pod/dataset-reader
#   kubectl -n corral cp dataset-reader:/data ./data        # while collection goes on
#   kubectl delete -f deploy/k8s/tools/dataset-reader.yaml
#
# Commits are durable and the reader opens torn shards, so a copy taken during collection is a
# valid dataset up to its last whole episode (`corral dataset info ./data`). Not part of the
# kustomization: apply it when needed. `image:` is any image with tar from your registry.
apiVersion: v1
kind: Pod
metadata:
  name: dataset-reader
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: dataset-reader
spec:
  automountServiceAccountToken: false
  enableServiceLinks: false
  restartPolicy: Never
  # Gone by itself after a day if forgotten.
  activeDeadlineSeconds: 86400
  securityContext:
    runAsNonRoot: true
    runAsUser: 10001
    runAsGroup: 10001
    seccompProfile:
      type: RuntimeDefault
  affinity:
    podAffinity:
      requiredDuringSchedulingIgnoredDuringExecution:
        - topologyKey: kubernetes.io/hostname
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: corral
              app.kubernetes.io/component: archiver
  containers:
    - name: reader
      image: busybox:stable
      imagePullPolicy: IfNotPresent
      command: ["sleep", "86400"]
      resources:
        requests:
          cpu: 50m
          memory: 32Mi
        limits:
          cpu: "1"
          memory: 256Mi
      securityContext:
        allowPrivilegeEscalation: false
        readOnlyRootFilesystem: true
        privileged: false
        capabilities:
          drop: ["ALL"]
      volumeMounts:
        - name: dataset
          mountPath: /data
          readOnly: true
  volumes:
    - name: dataset
      persistentVolumeClaim:
        # The archiver StatefulSet's claim: <template>-<statefulset>-<ordinal>.
        claimName: dataset-archiver-0
        readOnly: true
