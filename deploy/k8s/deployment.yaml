# N replicas of the service image over an S3 store; each with its own verified cache.
# Secrets it reads (create them before applying):
#   gnet-s3-readonly  access-key-id, secret-access-key: an object-store identity that can only
#                     read (serving never writes; move aliases with `gnet store promote`)
#   gnet-sequence     keys: GNET_SEQUENCE_KEY, one shared list of >= 32-byte keys, the first
#                     issuing (rotation: prepend a new key, drop the old after the token TTL);
#                     shared so that every replica resumes every replica's sequences
#   gnet-admin        token (optional): GNET_ADMIN_TOKEN
#   gnet-api-keys     keys.json: GNET_API_KEYS_FILE, callers and their quotas (required:
#                     behind a proxy every client would otherwise be one caller, able to
#                     step, resume and end the others' sequences; without the Secret the pod
#                     does not start, rather than serve without keys)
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
      automountServiceAccountToken: false  # the service never talks to the Kubernetes API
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
              valueFrom: {secretKeyRef: {name: gnet-s3-readonly, key: access-key-id}}
            - name: AWS_SECRET_ACCESS_KEY
              valueFrom: {secretKeyRef: {name: gnet-s3-readonly, key: secret-access-key}}
            - name: GNET_SEQUENCE_KEY
              valueFrom: {secretKeyRef: {name: gnet-sequence, key: keys}}
            - name: GNET_ADMIN_TOKEN
              valueFrom: {secretKeyRef: {name: gnet-admin, key: token, optional: true}}
            - {name: GNET_API_KEYS_FILE, value: /etc/gnet/keys.json}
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
            # 1 GiB holds the limits (service/README.md, "Limits"): ~120 MB process,
            # GNET_MODEL_MEMORY_MB 384, GNET_SEQUENCE_MEMORY_MB 256, GNET_MAX_INFLIGHT 32 bodies.
            requests: {cpu: 500m, memory: 512Mi, ephemeral-storage: 256Mi}
            limits: {cpu: "1", memory: 1Gi, ephemeral-storage: 2560Mi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: cache, mountPath: /cache}
            - {name: tmp, mountPath: /tmp}
            - {name: api-keys, mountPath: /etc/gnet, readOnly: true}
      volumes:
        - name: cache
          emptyDir: {sizeLimit: 2Gi}
        - name: tmp
          emptyDir: {medium: Memory, sizeLimit: 64Mi}
        - name: api-keys
          secret: {secretName: gnet-api-keys}
