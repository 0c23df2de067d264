# seg3d run as a Kubernetes Indexed Job: pod I of `completions` does shard I (JOB_COMPLETION_INDEX)
# of the sorted frames of every sequence under /data/scans, into /data/out/<sequence>/<frame>/.
# Kubernetes does not tell a pod the completion count, so --shard-count repeats it: keep the two
# equal. The pods always --resume, so a retried index skips the frames already done.
#
#   kubectl apply -f deploy/k8s/seg3d-shards.yaml
#   kubectl get job seg3d-shards -w                  # .status.completedIndexes, .failedIndexes
#   kubectl logs -f -l job-name=seg3d-shards --prefix
#   # resume after a failed or deleted Job: delete it and apply it again (done frames are skipped)
#   kubectl delete job seg3d-shards && kubectl apply -f deploy/k8s/seg3d-shards.yaml
#   # merge the manifests (in any pod that mounts the volume):
#   kubectl run seg3d-merge --rm -it --restart=Never --image=registry.example.com/seg3d:0.1.0 \
#     --overrides='{"spec":{"volumes":[{"name":"data","persistentVolumeClaim":{"claimName":"seg3d-data"}}],
#       "containers":[{"name":"m","image":"registry.example.com/seg3d:0.1.0","args":["merge","/data/out"],
#       "volumeMounts":[{"name":"data","mountPath":"/data"}]}]}}'
#
# Needs Kubernetes 1.29 or later (backoffLimitPerIndex; beta in 1.29 and 1.30, GA in 1.33) and a
# ReadWriteMany volume that every pod sees (NFS, CephFS, a cloud file store).
apiVersion: batch/v1
kind: Job
metadata:
  name: seg3d-shards
  labels: {app: seg3d-shards}
spec:
  completionMode: Indexed
  completions: 16          # the shard count: equal to --shard-count below
  parallelism: 4           # at most 4 pods at a time (the throttle)
  # Each index is retried on its own, up to 3 times; one index failing does not stop the others.
  backoffLimitPerIndex: 3
  maxFailedIndexes: 16
  # Exit 2 is bad input or flags: retrying cannot help, so the index fails at once. Any other
  # failure (1: writing, 4: backend, an evicted or OOM-killed pod) is retried.
  podFailurePolicy:
    rules:
      - action: FailIndex
        onExitCodes: {containerName: seg3d, operator: In, values: [2]}
      - action: Ignore
        onPodConditions: [{type: DisruptionTarget}]
  template:
    metadata:
      labels: {app: seg3d-shards}
    spec:
      restartPolicy: Never   # backoffLimitPerIndex and podFailurePolicy need it
      containers:
        - name: seg3d
          image: registry.example.com/seg3d:0.1.0
          args:
            - run
            - --sequences=/data/scans
            - --weights=/models/tv_synth_r18n.safetensors
            - --out=/data/out
            - --shard-count=16
            - --resume
          env:
            # The Vulkan loader (wgpu backend) wants a runtime folder.
            - {name: XDG_RUNTIME_DIR, value: /tmp}
          # One frame at a time uses every core the pod is given.
          resources:
            requests: {cpu: "2", memory: 2Gi}
            limits: {memory: 4Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: seg3d-data}
