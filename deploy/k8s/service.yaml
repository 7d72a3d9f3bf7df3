apiVersion: v1
kind: Service
metadata:
  name: gnet
  labels: {app.kubernetes.io/name: gnet}
spec:
  selector: {app.kubernetes.io/name: gnet}
  ports:
    - {name: http, port: 80, targetPort: http}
