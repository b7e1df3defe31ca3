# Workers as a StatefulSet: see kustomization.yaml here and the top of worker.yaml.
apiVersion: v1
kind: Service
metadata:
  name: worker
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: worker
spec:
  # Headless, without ports: only the StatefulSet's governing Service.
  clusterIP: None
  selector:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: worker
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: worker
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: worker
spec:
  replicas: 2
  serviceName: worker
  # Workers do not depend on each other: start and stop them all at once.
  podManagementPolicy: Parallel
  # Keep each worker's spool when it is scaled away or the StatefulSet deleted: its episodes
  # are delivered when that ordinal comes back.
  persistentVolumeClaimRetentionPolicy:
    whenDeleted: Retain
    whenScaled: Retain
  selector:
    matchLabels:
      app.kubernetes.io/name: corral
      app.kubernetes.io/component: worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: corral
        app.kubernetes.io/component: worker
    spec:
      automountServiceAccountToken: false
      enableServiceLinks: false
      terminationGracePeriodSeconds: 45
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: corral
              app.kubernetes.io/component: worker
      containers:
        - name: worker
          image: corral:latest
          imagePullPolicy: IfNotPresent
          # Plain tcp/ across the cluster network: corral refuses it beyond loopback unless
          # told it is meant (`--insecure` of every role and probe; components/tls turns it off).
          env:
            - name: POD_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: CORRAL_INSECURE
              value: "true"
          args:
            - --config
            - /etc/corral/config/corral.toml
            - worker
            - --connect
            - tcp/router.corral.svc.cluster.local:7447
            # worker-0, worker-1, …: stable, so the spool on the claim is this worker's own.
            - --id
            - $(POD_NAME)
            - --capacity
            - "4"
          # Ready: its liveliness token, under its id (the host name, which is the pod name),
          # is on the bus: the coordinator can give it sessions. A rollout (maxUnavailable 0)
          # waits for it before it stops an old worker. No liveness probe: restarting workers
          # during a router outage would only end their sessions.
          readinessProbe:
            exec:
              command:
                - /usr/local/bin/corral
                - health
                - worker
                - --connect
                - tcp/router.corral.svc.cluster.local:7447
                - --timeout-s
                - "3"
            initialDelaySeconds: 5
            periodSeconds: 30
            timeoutSeconds: 6
            failureThreshold: 3
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              cpu: "4"
              memory: 4Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            privileged: false
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /etc/corral/config
              readOnly: true
            - name: spool
              mountPath: /var/lib/corral/spool
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          configMap:
            name: corral-config
            defaultMode: 0440
            items:
              - { key: corral.toml, path: corral.toml }
        # No certificates: under TLS each worker presents its own, so components/tls replaces
        # these workers with one StatefulSet per worker identity (components/tls/workers.yaml).
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
  volumeClaimTemplates:
    - metadata:
        name: spool
        labels:
          app.kubernetes.io/name: corral
          app.kubernetes.io/component: worker
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            # Above spool_max_bytes in config/corral.toml.
            storage: 6Gi
