# A swarm sweep as a Kubernetes Indexed Job: completions shards, parallelism at a time, each
# pod one shard (`--shard env`: JOB_COMPLETION_INDEX of SWARM_SHARD_COUNT, which must equal
# `completions`) written to a shared volume; then merge them with
#   swarm sweep merge /results/stress/shard-* --out /results/stress
# (a Job of its own, or by hand). /dev/shm is a memory emptyDir: a container's default
# /dev/shm is 64 MiB, too small for runs with many vehicles.
apiVersion: batch/v1
kind: Job
metadata:
  name: swarm-sweep-stress
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 8
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: swarm:latest        # an image with the swarm binary and the repository's configs/
          workingDir: /swarm
          command: ["sh", "-c"]
          args:
            - >-
              mkdir -p /results/stress/shard-$JOB_COMPLETION_INDEX &&
              exec swarm sweep configs/sweeps/stress.toml --shard env
              --out /results/stress/shard-$JOB_COMPLETION_INDEX --jobs 2 --quiet
          env:
            - name: SWARM_SHARD_COUNT
              value: "16"            # = completions
          resources:
            requests: { cpu: "2", memory: 4Gi }
          volumeMounts:
            - { name: shm, mountPath: /dev/shm }
            - { name: results, mountPath: /results }
      volumes:
        - name: shm
          emptyDir: { medium: Memory, sizeLimit: 1Gi }
        - name: results
          persistentVolumeClaim: { claimName: swarm-results }   # ReadWriteMany
