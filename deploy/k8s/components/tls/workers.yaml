# Workers under TLS: one StatefulSet of one pod per worker identity, instead of the base's
# scalable Deployment (or components/durable-workers' StatefulSet), because each worker host
# presents a certificate of its own, `worker-<id>`, and the router's access control lets it
# serve only its own control key: one stolen key is one worker. Replicas of one pod template
# could only share one certificate. Each has a fixed id and its own spool claim, so a
# restarted or rescheduled worker keeps its id and delivers what it had spooled.
#
# To add worker w3: copy a StatefulSet below with w3 for w2, add worker-w3.pem and
# worker-w3-key.pem (deploy/tls/gen-certs.sh DIR worker-w3) to the Secret in kustomization.yaml,
# and w3 to the router's --acl-worker there.
apiVersion: v1
kind: Service
metadata:
  name: workers
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: worker
spec:
  # Headless, without ports: only the StatefulSets' governing Service.
  clusterIP: None
  selector:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: worker
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: worker-w1
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: worker
    app.kubernetes.io/instance: worker-w1
spec:
  # One pod, always the same worker: a StatefulSet never runs two at once (two workers with
  # one id would split its sessions).
  replicas: 1
  serviceName: workers
  persistentVolumeClaimRetentionPolicy:
    whenDeleted: Retain
    whenScaled: Retain
  selector:
    matchLabels:
      app.kubernetes.io/name: corral
      app.kubernetes.io/component: worker
      app.kubernetes.io/instance: worker-w1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: corral
        app.kubernetes.io/component: worker
        app.kubernetes.io/instance: worker-w1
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
          args:
            - --config
            - /etc/corral/config/corral.toml
            - worker
            - --connect
            - tls/router.corral.svc.cluster.local:7447
            # A fixed id: the certificate worker-w1 is this worker's, and its own only.
            - --id
            - w1
            - --capacity
            - "4"
            - --tls-dir
            - /etc/corral/tls
          # Ready: its liveliness token is on the bus. The probe names the id and the identity
          # (the host name is the pod name, worker-w1-0, not the worker id).
          readinessProbe:
            exec:
              command:
                - /usr/local/bin/corral
                - health
                - worker
                - --connect
                - tls/router.corral.svc.cluster.local:7447
                - --id
                - w1
                - --tls-dir
                - /etc/corral/tls
                - --identity
                - worker-w1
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
        # Only this worker's certificate and key.
        - name: tls
          secret:
            secretName: corral-tls
            defaultMode: 0440
            items:
              - { key: ca.pem, path: ca.pem }
              - { key: worker-w1.pem, path: worker-w1.pem }
              - { key: worker-w1-key.pem, path: worker-w1-key.pem }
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
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: worker-w2
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: worker
    app.kubernetes.io/instance: worker-w2
spec:
  # One pod, always the same worker: a StatefulSet never runs two at once (two workers with
  # one id would split its sessions).
  replicas: 1
  serviceName: workers
  persistentVolumeClaimRetentionPolicy:
    whenDeleted: Retain
    whenScaled: Retain
  selector:
    matchLabels:
      app.kubernetes.io/name: corral
      app.kubernetes.io/component: worker
      app.kubernetes.io/instance: worker-w2
  template:
    metadata:
      labels:
        app.kubernetes.io/name: corral
        app.kubernetes.io/component: worker
        app.kubernetes.io/instance: worker-w2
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
          args:
            - --config
            - /etc/corral/config/corral.toml
            - worker
            - --connect
            - tls/router.corral.svc.cluster.local:7447
            # A fixed id: the certificate worker-w2 is this worker's, and its own only.
            - --id
            - w2
            - --capacity
            - "4"
            - --tls-dir
            - /etc/corral/tls
          # Ready: its liveliness token is on the bus. The probe names the id and the identity
          # (the host name is the pod name, worker-w2-0, not the worker id).
          readinessProbe:
            exec:
              command:
                - /usr/local/bin/corral
                - health
                - worker
                - --connect
                - tls/router.corral.svc.cluster.local:7447
                - --id
                - w2
                - --tls-dir
                - /etc/corral/tls
                - --identity
                - worker-w2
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
        # Only this worker's certificate and key.
        - name: tls
          secret:
            secretName: corral-tls
            defaultMode: 0440
            items:
              - { key: ca.pem, path: ca.pem }
              - { key: worker-w2.pem, path: worker-w2.pem }
              - { key: worker-w2-key.pem, path: worker-w2-key.pem }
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
