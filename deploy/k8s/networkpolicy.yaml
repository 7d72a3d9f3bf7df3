# Who may talk to the serving pods, and whom they may talk to: HTTP (8000) and gRPC (8001)
# in from pods of this namespace (the Service, an ingress, Prometheus); out only to the
# object store (SeaweedFS here, 8333) and DNS. Nothing else: a compromised replica cannot
# reach the Kubernetes API or other services.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: gnet
spec:
  podSelector:
    matchLabels: {app.kubernetes.io/name: gnet}
  policyTypes: [Ingress, Egress]
  ingress:
    - from:
        - podSelector: {}
      ports:
        - {protocol: TCP, port: 8000}
        - {protocol: TCP, port: 8001}
  egress:
    - to:
        - podSelector:
            matchLabels: {app.kubernetes.io/name: seaweedfs}
      ports:
        - {protocol: TCP, port: 8333}
    - to:
        - namespaceSelector: {}
          podSelector:
            matchLabels: {k8s-app: kube-dns}
      ports:
        - {protocol: UDP, port: 53}
        - {protocol: TCP, port: 53}
