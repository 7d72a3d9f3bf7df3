# N replicas of the service image over an S3 store; each with its own verified cache.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: gnet
  labels: {app.kubernetes.io/name: gnet}
spec:
  replicas: 3
  selector:
    matchLabels: {app.kubernetes.io/name: gnet}
  strategy:
    type: RollingUpdate
    rollingUpdate: {maxUnavailable: 0, maxSurge: 1}
  template:
    metadata:
      labels: {app.kubernetes.io/name: gnet}
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      terminationGracePeriodSeconds: 15
      containers:
        - name: gnet
          image: gnet-service:latest
          imagePullPolicy: IfNotPresent
          ports:
            - {name: http, containerPort: 8000}
          env:
            - {name: GNET_STORE, value: "s3://gnet/store"}
            - {name: GNET_CACHE_DIR, value: /cache}
            # below the cache volume's sizeLimit (2Gi), so the kubelet never evicts the pod
            # for it: least recently loaded versions go first, pinned ones never
            - {name: GNET_CACHE_MAX_MB, value: "1500"}
            - {name: GNET_MODELS, value: maniac}
            - {name: GNET_RELOAD_INTERVAL_S, value: "1"}
            - {name: AWS_ENDPOINT_URL, value: "http://seaweedfs:8333"}
            - {name: AWS_REGION, value: us-east-1}
            - name: AWS_ACCESS_KEY_ID
              valueFrom: {secretKeyRef: {name: gnet-s3, key: access-key-id}}
            - name: AWS_SECRET_ACCESS_KEY
              valueFrom: {secretKeyRef: {name: gnet-s3, key: secret-access-key}}
            - name: GNET_ADMIN_TOKEN
              valueFrom: {secretKeyRef: {name: gnet-admin, key: token, optional: true}}
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 2
            failureThreshold: 2
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
            failureThreshold: 3
          startupProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 2
            failureThreshold: 30
          resources:
            requests: {cpu: 500m, memory: 512Mi}
            limits: {cpu: "1", memory: 1Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: cache, mountPath: /cache}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: cache
          emptyDir: {sizeLimit: 2Gi}
        - name: tmp
          emptyDir: {medium: Memory, sizeLimit: 64Mi}
