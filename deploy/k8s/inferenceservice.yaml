# KServe: the same image as a custom predictor speaking the Open Inference Protocol
# (v2: /v2/models/{name}/infer, /v2/health/ready). KServe downloads storageUri into
# /mnt/models; here the service reads the store itself (GNET_STORE), so it keeps its
# verified cache and hot reload of aliases. Secrets: as deploy/k8s/deployment.yaml.
apiVersion: serving.kserve.io/v1beta1
kind: InferenceService
metadata:
  name: gnet
  annotations:
    serving.kserve.io/enable-prometheus-scraping: "true"
spec:
  predictor:
    minReplicas: 2
    maxReplicas: 8
    automountServiceAccountToken: false
    securityContext:
      runAsNonRoot: true
      runAsUser: 10001
      seccompProfile: {type: RuntimeDefault}
    containers:
      - name: kserve-container
        image: gnet-service:latest
        ports:
          - {name: h1c, containerPort: 8000, protocol: TCP}
        env:
          - {name: GNET_STORE, value: "s3://gnet/store"}
          - {name: GNET_CACHE_DIR, value: /cache}
          - {name: GNET_CACHE_MAX_MB, value: "1500"}  # below the volume's 2Gi sizeLimit
          - {name: GNET_MODELS, value: maniac}
          - {name: AWS_ENDPOINT_URL, value: "http://seaweedfs:8333"}
          - {name: AWS_REGION, value: us-east-1}
          - name: AWS_ACCESS_KEY_ID
            valueFrom: {secretKeyRef: {name: gnet-s3-readonly, key: access-key-id}}
          - name: AWS_SECRET_ACCESS_KEY
            valueFrom: {secretKeyRef: {name: gnet-s3-readonly, key: secret-access-key}}
          - name: GNET_SEQUENCE_KEY
            valueFrom: {secretKeyRef: {name: gnet-sequence, key: keys}}
          # Behind KServe's queue proxy every client has its address: keys tell them apart.
          - {name: GNET_API_KEYS_FILE, value: /etc/gnet/keys.json}
        readinessProbe:
          httpGet: {path: /v2/health/ready, port: 8000}
          periodSeconds: 2
        livenessProbe:
          httpGet: {path: /healthz, port: 8000}
          periodSeconds: 10
        resources:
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
