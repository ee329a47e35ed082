apiVersion: apps/v1
kind: Deployment
metadata:
  name: rendasunder-gateway
  labels: {app.kubernetes.io/name: rendasunder, app.kubernetes.io/component: gateway}
spec:
  replicas: 1  # the SQLite database is local to one gateway
  strategy: {type: Recreate}
  selector:
    matchLabels: {app.kubernetes.io/name: rendasunder, app.kubernetes.io/component: gateway}
  template:
    metadata:
      labels: {app.kubernetes.io/name: rendasunder, app.kubernetes.io/component: gateway}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, fsGroup: 10001}
      containers:
        - name: gateway
          image: rendasunder/gateway
          env:
            - {name: RENDASUNDER_COORDINATOR, value: "tcp://coordinator:7000"}
            - {name: RENDASUNDER_DEFAULT_DATASET, value: invesalius_cranium_ct}
            - name: RENDASUNDER_TOKEN
              valueFrom: {secretKeyRef: {name: rendasunder-token, key: token}}  # required: no token, no gateway
          ports:
            - {name: http, containerPort: 8000}
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
          resources:
            requests: {cpu: 500m, memory: 512Mi}
            limits: {cpu: "2", memory: 2Gi}
          volumeMounts:
            - {name: datasets, mountPath: /data, readOnly: true}
            - {name: state, mountPath: /var/lib/rendasunder}
      volumes:
        - name: datasets
          persistentVolumeClaim: {claimName: rendasunder-datasets, readOnly: true}
        - name: state
          persistentVolumeClaim: {claimName: rendasunder-gateway-state}
---
apiVersion: v1
kind: Service
metadata:
  name: gateway
spec:
  selector: {app.kubernetes.io/name: rendasunder, app.kubernetes.io/component: gateway}
  ports:
    - {name: http, port: 80, targetPort: http}
---
apiVersion: networking.k8s.io/v1
kind: Ingress
metadata:
  name: rendasunder
  annotations:
    # Live sessions are long-lived WebSockets.
    nginx.ingress.kubernetes.io/proxy-read-timeout: "3600"
    nginx.ingress.kubernetes.io/proxy-send-timeout: "3600"
spec:
  rules:
    - http:
        paths:
          - path: /
            pathType: Prefix
            backend:
              service: {name: gateway, port: {name: http}}
