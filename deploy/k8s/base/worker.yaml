# Simulator workers: a Deployment, scaled by hand (`kubectl -n corral scale deployment/worker
# --replicas=N`) or by the HorizontalPodAutoscaler below. Each pod is one worker whose id is its
# pod name (downward API), unique in the fleet; the coordinator sees a new worker join and a
# gone one leave, and moves a gone worker's operators to another.
#
# Durability trade-off: the spool is an emptyDir. An episode is acknowledged end to end only
# once the archiver has committed it, and the spool keeps it until then, across a crash of the
# container (the emptyDir survives container restarts). It does NOT survive the pod: if the pod
# is deleted, evicted or its node dies while episodes wait for the archiver (say during an
# archiver outage), those episodes are lost. On SIGTERM a worker keeps delivering for 10 s
# before it exits. When that is not good enough, use the durable-workers component
# (components/durable-workers): workers as a StatefulSet with one PersistentVolumeClaim per
# worker and stable ids (worker-0, worker-1, …), so a restarted or rescheduled worker delivers
# what it had spooled.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: worker
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: worker
spec:
  replicas: 2
  strategy:
    type: RollingUpdate
    rollingUpdate:
      # Bring the new worker up before an old one goes: the pool never shrinks during a rollout.
      maxSurge: 1
      maxUnavailable: 0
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
      # The worker's delivery drain (10 s) and a margin.
      terminationGracePeriodSeconds: 45
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      # Spread workers over nodes, so one node going down takes few sessions with it.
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
            # A session steps physics and renders a camera frame each tick at the control rate;
            # `corral bench sim` measures how many one worker sustains. 4 sessions: ~1-2 cores.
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
        # Lost with the pod (see the top of this file). sizeLimit above spool_max_bytes
        # (config/corral.toml), or the kubelet evicts the pod before backpressure starts.
        - name: spool
          emptyDir:
            sizeLimit: 6Gi
        # No certificates: under TLS each worker presents its own, so components/tls replaces
        # these workers with one StatefulSet per worker identity (components/tls/workers.yaml).
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
---
# An example: scale workers on CPU between 2 and 20. A worker's CPU follows the sessions it
# runs, so this adds workers as operators join. Scaling down ends a worker's running episodes
# (its operators are moved to another worker and record again), so scale down slowly.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: worker
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: worker
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: worker
  minReplicas: 2
  maxReplicas: 20
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 60
      policies:
        - type: Pods
          value: 4
          periodSeconds: 60
    scaleDown:
      stabilizationWindowSeconds: 900
      policies:
        - type: Pods
          value: 1
          periodSeconds: 300
---
# Voluntary disruptions (node drains, cluster upgrades) take one worker at a time.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: worker
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: worker
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: corral
      app.kubernetes.io/component: worker
