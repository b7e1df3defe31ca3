# Optional: the web teleop page (`corral gateway`). Operators open it in a browser and drive
# through its WebSocket bridge to the bus; it holds no credentials (operators log in with their
# own token). The Service is ClusterIP: expose it with an Ingress (WebSocket upgrade on /ws,
# TLS terminated there) or `kubectl -n corral port-forward service/gateway 8090`. Not wanted?
# Drop gateway.yaml from kustomization.yaml.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: gateway
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: gateway
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: corral
      app.kubernetes.io/component: gateway
  template:
    metadata:
      labels:
        app.kubernetes.io/name: corral
        app.kubernetes.io/component: gateway
    spec:
      automountServiceAccountToken: false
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
        - name: gateway
          image: corral:latest
          imagePullPolicy: IfNotPresent
          # Plain tcp/ across the cluster network: corral refuses it beyond loopback unless
          # told it is meant (`--insecure` of every role and probe; components/tls turns it off).
          env:
            - name: CORRAL_INSECURE
              value: "true"
          args:
            - gateway
            - --listen
            - 0.0.0.0:8090
            - --connect
            - tcp/router.corral.svc.cluster.local:7447
          ports:
            - name: http
              containerPort: 8090
              protocol: TCP
          readinessProbe:
            httpGet:
              path: /
              port: http
            periodSeconds: 10
          livenessProbe:
            httpGet:
              path: /
              port: http
            initialDelaySeconds: 5
            periodSeconds: 20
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
            - name: tls
              mountPath: /etc/corral/tls
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: tls
          secret:
            secretName: corral-tls
            optional: true
            defaultMode: 0440
            items:
              - { key: ca.pem, path: ca.pem }
              - { key: gateway.pem, path: gateway.pem }
              - { key: gateway-key.pem, path: gateway-key.pem }
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
---
apiVersion: v1
kind: Service
metadata:
  name: gateway
  namespace: corral
  labels:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: gateway
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: corral
    app.kubernetes.io/component: gateway
  ports:
    - name: http
      port: 8090
      targetPort: http
      protocol: TCP
