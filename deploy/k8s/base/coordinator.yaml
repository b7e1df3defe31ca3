# The coordinator: one replica (it is the single source of truth for assignments and counts),
# a StatefulSet so that its PersistentVolumeClaim `state-coordinator-0` follows it across
# restarts and nodes. The SQLite file on it (state_path in secrets/coordinator.toml) keeps
# sessions and counted episodes exact across a restart, even a kill.
#
# /etc/corral/config is one projected volume: coordinator.toml from the Secret corral-operators
# (it holds the operators' token hashes) and plan.toml from the ConfigMap corral-config, side by
# side, since plan_file is relative to the config file.
apiVersion: v1
kind: Service
metadata:
  name: coordinator
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: coordinator
spec:
  # Headless: the StatefulSet's governing Service, and coordinator-0.coordinator:8080 for the
  # dashboard inside the namespace.
  clusterIP: None
  selector:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: coordinator
  ports:
    - name: dashboard
      port: 8080
      targetPort: dashboard
      protocol: TCP
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: coordinator
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: coordinator
spec:
  replicas: 1
  serviceName: coordinator
  selector:
    matchLabels:
      app.kubernetes.io/name: corral
      app.kubernetes.io/component: coordinator
  template:
    metadata:
      labels:
        app.kubernetes.io/name: corral
        app.kubernetes.io/component: coordinator
    spec:
      automountServiceAccountToken: false
      enableServiceLinks: false
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: coordinator
          image: corral:latest
          imagePullPolicy: IfNotPresent
          # Plain tcp/ across the cluster network: corral refuses it beyond loopback unless
          # told it is meant (`--insecure` of every role and probe; components/tls turns it off).
          env:
            - name: CORRAL_INSECURE
              value: "true"
          args:
            - --config
            - /etc/corral/config/coordinator.toml
            - coordinator
            - --connect
            - tcp/router.corral.svc.cluster.local:7447
          ports:
            - name: dashboard
              containerPort: 8080
              protocol: TCP
          # Alive: the coordinator's own dashboard answers (no bus involved, so a router outage
          # does not restart it). Ready: it answers a status request over the bus, through the
          # router (`corral health coordinator`, run by path: the image has no shell).
          livenessProbe:
            httpGet:
              path: /status.json
              port: dashboard
            initialDelaySeconds: 5
            periodSeconds: 20
            timeoutSeconds: 5
            failureThreshold: 3
          readinessProbe:
            exec:
              command:
                - /usr/local/bin/corral
                - health
                - coordinator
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
              cpu: 100m
              memory: 128Mi
            limits:
              cpu: "1"
              memory: 512Mi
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
            - name: state
              mountPath: /var/lib/corral/state
            - name: tls
              mountPath: /etc/corral/tls
              readOnly: true
            # SQLite's temporary files.
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          projected:
            defaultMode: 0440
            sources:
              - secret:
                  name: corral-operators
                  items:
                    - { key: coordinator.toml, path: coordinator.toml }
              - configMap:
                  name: corral-config
                  items:
                    - { key: plan.toml, path: plan.toml }
        - name: tls
          secret:
            secretName: corral-tls
            optional: true
            defaultMode: 0440
            items:
              - { key: ca.pem, path: ca.pem }
              - { key: coordinator.pem, path: coordinator.pem }
              - { key: coordinator-key.pem, path: coordinator-key.pem }
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
  volumeClaimTemplates:
    - metadata:
        name: state
        labels:
          app.kubernetes.io/name: corral
          app.kubernetes.io/component: coordinator
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 1Gi
