# The Zenoh router (`corral router`, Zenoh's router mode embedded in the corral binary): the
# rendezvous point every other role connects to, through the ClusterIP Service `router`.
#
# One replica on purpose. Two routers behind one Service would not know each other, and the
# clients on one would never see the clients on the other. `Recreate` keeps a rollout from
# running two at once; clients reconnect by themselves once the new pod is up. To reach the
# router from outside the cluster (operators' teleop clients, workers on other machines), add
# the external-router component (components/external-router: a LoadBalancer Service, with a
# NodePort variant in its comments) — over TLS (overlays/tls) on anything but a lab network.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: router
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: router
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: corral
      app.kubernetes.io/component: router
  template:
    metadata:
      labels:
        app.kubernetes.io/name: corral
        app.kubernetes.io/component: router
    spec:
      automountServiceAccountToken: false
      # No ROUTER_PORT=tcp://… style variables from the Services in the namespace.
      enableServiceLinks: false
      terminationGracePeriodSeconds: 15
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: router
          image: corral:latest
          # The image is built and loaded on the nodes, not pulled (`:latest` would default to
          # Always). With a registry, set the image in kustomization.yaml (`images:`).
          imagePullPolicy: IfNotPresent
          # Plain tcp/ across the cluster network: corral refuses it beyond loopback unless
          # told it is meant (`--insecure` of every role and probe; components/tls turns it off).
          env:
            - name: CORRAL_INSECURE
              value: "true"
          args:
            - router
            - --listen
            - tcp/0.0.0.0:7447
          ports:
            - name: zenoh
              containerPort: 7447
              protocol: TCP
          # Started and alive: the port accepts TCP connections (cheap, and a TLS or access
          # control mistake does not restart the router). Ready: a Zenoh client session to this
          # pod opens (`corral health router`, run by path: the image has no shell).
          startupProbe:
            tcpSocket:
              port: zenoh
            periodSeconds: 2
            failureThreshold: 30
          readinessProbe:
            exec:
              command:
                - /usr/local/bin/corral
                - health
                - router
                - --connect
                - tcp/127.0.0.1:7447
                - --timeout-s
                - "3"
            periodSeconds: 15
            timeoutSeconds: 6
            failureThreshold: 2
          livenessProbe:
            tcpSocket:
              port: zenoh
            periodSeconds: 20
            failureThreshold: 3
          resources:
            requests:
              cpu: 100m
              memory: 128Mi
            limits:
              cpu: "2"
              memory: 512Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            privileged: false
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tls
              mountPath: /etc/corral/tls
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        # TLS: empty unless components/tls fills the Secret corral-tls (tls-secret.yaml).
        - name: tls
          secret:
            secretName: corral-tls
            optional: true
            defaultMode: 0440
            items:
              - { key: ca.pem, path: ca.pem }
              - { key: router.pem, path: router.pem }
              - { key: router-key.pem, path: router-key.pem }
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
---
apiVersion: v1
kind: Service
metadata:
  name: router
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: router
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: router
  ports:
    - name: zenoh
      port: 7447
      targetPort: zenoh
      protocol: TCP
