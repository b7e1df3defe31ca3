# The archiver: the one writer of the dataset. One replica, a StatefulSet so that its
# PersistentVolumeClaim `dataset-archiver-0` follows it across restarts and nodes. No other
# pod mounts the dataset: workers deliver episodes to the archiver over the bus, and
# tools/dataset-reader.yaml mounts it read-only to copy it out (README.md).
apiVersion: v1
kind: Service
metadata:
  name: archiver
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: archiver
spec:
  # Headless, without ports: only the StatefulSet's governing Service. The archiver listens on
  # nothing; it connects to the router.
  clusterIP: None
  selector:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: archiver
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: archiver
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: archiver
spec:
  replicas: 1
  serviceName: archiver
  selector:
    matchLabels:
      app.kubernetes.io/name: corral
      app.kubernetes.io/component: archiver
  template:
    metadata:
      labels:
        app.kubernetes.io/name: corral
        app.kubernetes.io/component: archiver
    spec:
      automountServiceAccountToken: false
      enableServiceLinks: false
      # A commit in flight finishes (fsync) before the archiver exits on SIGTERM.
      terminationGracePeriodSeconds: 60
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: archiver
          image: corral:latest
          imagePullPolicy: IfNotPresent
          # Plain tcp/ across the cluster network: corral refuses it beyond loopback unless
          # told it is meant (`--insecure` of every role and probe; components/tls turns it off).
          env:
            - name: CORRAL_INSECURE
              value: "true"
          args:
            - --config
            - /etc/corral/config/corral.toml
            - archiver
            - --connect
            - tcp/router.corral.svc.cluster.local:7447
            - --out
            - /var/lib/corral/data
            # The receipt-signing key, on the claim too: a rescheduled archiver keeps the key
            # the coordinator pinned.
            - --key
            - /var/lib/corral/data/archiver.key
          # Ready: its liveliness token is on the bus (`corral health archiver`, run by path:
          # the image has no shell). No liveness probe: restarting the archiver during a router
          # outage would help nothing; it exits non-zero when the dataset cannot be written,
          # and the kubelet restarts it then. Workers keep its episodes spooled meanwhile.
          readinessProbe:
            exec:
              command:
                - /usr/local/bin/corral
                - health
                - archiver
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
              cpu: 250m
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 2Gi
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
            - name: dataset
              mountPath: /var/lib/corral/data
            - name: tls
              mountPath: /etc/corral/tls
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          configMap:
            name: corral-config
            defaultMode: 0440
            items:
              - { key: corral.toml, path: corral.toml }
        - name: tls
          secret:
            secretName: corral-tls
            optional: true
            defaultMode: 0440
            items:
              - { key: ca.pem, path: ca.pem }
              - { key: archiver.pem, path: archiver.pem }
              - { key: archiver-key.pem, path: archiver-key.pem }
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
  volumeClaimTemplates:
    - metadata:
        name: dataset
        labels:
          app.kubernetes.io/name: corral
          app.kubernetes.io/component: archiver
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 100Gi
