apiVersion: apps/v1
kind: Deployment
metadata:
  name: rendasunder-coordinator
  labels: {app.kubernetes.io/name: rendasunder, app.kubernetes.io/component: coordinator}
spec:
  replicas: 1  # one coordinator: it owns the brick directory
  selector:
    matchLabels: {app.kubernetes.io/name: rendasunder, app.kubernetes.io/component: coordinator}
  template:
    metadata:
      labels: {app.kubernetes.io/name: rendasunder, app.kubernetes.io/component: coordinator}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001}
      containers:
        - name: coordinator
          image: rendasunder/cluster
          args: ["rendasunder-coordinator", "--data", "/data", "--bind", "0.0.0.0", "--port", "7000",
                 "--replication", "2", "--lb-threshold", "0.8"]
          ports:
            - {name: clients, containerPort: 7000}
            - {name: workers, containerPort: 7001}
          readinessProbe:
            tcpSocket: {port: clients}
            periodSeconds: 5
          livenessProbe:
            tcpSocket: {port: clients}
            periodSeconds: 10
          resources:
            requests: {cpu: 500m, memory: 512Mi}
            limits: {cpu: "1", memory: 2Gi}
          volumeMounts:
            - {name: datasets, mountPath: /data, readOnly: true}
      volumes:
        - name: datasets
          persistentVolumeClaim: {claimName: rendasunder-datasets, readOnly: true}
---
apiVersion: v1
kind: Service
metadata:
  name: coordinator
spec:
  selector: {app.kubernetes.io/name: rendasunder, app.kubernetes.io/component: coordinator}
  ports:
    - {name: clients, port: 7000, targetPort: clients}
    - {name: workers, port: 7001, targetPort: workers}
