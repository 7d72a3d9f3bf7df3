# CPU is what a replica runs out of (onnxruntime on one thread per request batch).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: gnet
spec:
  scaleTargetRef: {apiVersion: apps/v1, kind: Deployment, name: gnet}
  minReplicas: 3
  maxReplicas: 12
  metrics:
    - type: Resource
      resource:
        name: cpu
        target: {type: Utilization, averageUtilization: 70}
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
