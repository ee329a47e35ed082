# Workers: their count is `replicas` (kustomization.yaml), threads and memory budget are their
# arguments; give each the CPUs of its threads and memory above its budget. Peers send each
# other tile pieces at the pod address on port 7100.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: rendasunder-worker
  labels: {app.kubernetes.io/name: rendasunder, app.kubernetes.io/component: worker}
spec:
  serviceName: rendasunder-worker
  replicas: 4
  podManagementPolicy: Parallel
  selector:
    matchLabels: {app.kubernetes.io/name: rendasunder, app.kubernetes.io/component: worker}
  template:
    metadata:
      labels: {app.kubernetes.io/name: rendasunder, app.kubernetes.io/component: worker}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001}
      containers:
        - name: worker
          image: rendasunder/cluster
          env:
            - name: POD_IP
              valueFrom: {fieldRef: {fieldPath: status.podIP}}
          args: ["rendasunder-worker", "--coordinator", "tcp://coordinator:7001", "--data", "/data",
                 "--host", "$(POD_IP)", "--tile-port", "7100", "--threads", "4",
                 "--memory-budget", "6442450944"]
          ports:
            - {name: tiles, containerPort: 7100}
          readinessProbe:
            tcpSocket: {port: tiles}
            periodSeconds: 5
          livenessProbe:
            tcpSocket: {port: tiles}
            periodSeconds: 10
          resources:
            requests: {cpu: "4", memory: 7Gi}
            limits: {cpu: "4", memory: 8Gi}
          volumeMounts:
            - {name: datasets, mountPath: /data, readOnly: true}
      volumes:
        - name: datasets
          persistentVolumeClaim: {claimName: rendasunder-datasets, readOnly: true}
---
apiVersion: v1
kind: Service
metadata:
  name: rendasunder-worker
spec:
  clusterIP: None  # headless: stable names for the StatefulSet's pods
  selector: {app.kubernetes.io/name: rendasunder, app.kubernetes.io/component: worker}
  ports:
    - {name: tiles, port: 7100, targetPort: tiles}
