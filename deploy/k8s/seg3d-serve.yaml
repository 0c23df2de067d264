# seg3d serve on Kubernetes: a Deployment of the Open Inference Protocol server and a Service.
# The image is any that holds the seg3d binary and the models (README, "Serving").
apiVersion: apps/v1
kind: Deployment
metadata:
  name: seg3d-serve
  labels: {app: seg3d-serve}
spec:
  replicas: 2
  selector:
    matchLabels: {app: seg3d-serve}
  template:
    metadata:
      labels: {app: seg3d-serve}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8000"
        prometheus.io/path: /metrics
    spec:
      # Longer than --shutdown-timeout-s: the server finishes the requests it admitted and exits
      # before the kubelet's SIGKILL.
      terminationGracePeriodSeconds: 40
      containers:
        - name: seg3d
          image: registry.example.com/seg3d:0.1.0
          args:
            - serve
            - --model=maskrcnn=/models/tv_synth_r18n.safetensors
            - --listen=0.0.0.0:8000
            - --depth-scale=1000
            - --workers=1
            - --queue=8
            - --shutdown-timeout-s=30
          ports:
            - {name: http, containerPort: 8000}
          env:
            # The Vulkan loader (wgpu backend) wants a runtime folder.
            - {name: XDG_RUNTIME_DIR, value: /tmp}
          # One worker: one frame at a time uses every core it is given.
          resources:
            requests: {cpu: "2", memory: 512Mi}
            limits: {memory: 1Gi}
          # 200 once the model is loaded and warmed up; 503 from the moment the pod is told to
          # stop, so that the Service sends it nothing new.
          readinessProbe:
            httpGet: {path: /v2/health/ready, port: http}
            periodSeconds: 2
            failureThreshold: 1
          livenessProbe:
            httpGet: {path: /v2/health/live, port: http}
            periodSeconds: 10
            failureThreshold: 3
          startupProbe:
            httpGet: {path: /v2/health/live, port: http}
            periodSeconds: 1
            failureThreshold: 30
---
apiVersion: v1
kind: Service
metadata:
  name: seg3d-serve
spec:
  selector: {app: seg3d-serve}
  ports:
    - {name: http, port: 8000, targetPort: http}
