# A Ray cluster for `lfd-nemo extract ... --ray auto` (docs/scaling.md), on AWS with the Ray
# cluster launcher:
#
#   ray up examples/ray-cluster.yaml
#   ray rsync-up examples/ray-cluster.yaml tasks demos /home/ubuntu/lab   # or use shared storage
#   ray exec examples/ray-cluster.yaml \
#       "cd /home/ubuntu/lab && lfd-nemo extract tasks/*.yaml --ray auto --ray-videos store"
#   ray rsync-down examples/ray-cluster.yaml /home/ubuntu/lab/out ./out
#   ray down examples/ray-cluster.yaml
#
# The detectors land in the head node's cache (~/.cache/lfd-nemo); the videos travel through
# Ray's object store (--ray-videos store), so the workers need no copy of them. Change the
# region, instance types and the worker count to taste; any provider the launcher supports
# (GCP, Azure, vSphere, on-premise machines over SSH) works the same way, and on Kubernetes
# use KubeRay (a RayCluster resource with the same image and pip line) instead.
cluster_name: lfd-nemo

max_workers: 16
idle_timeout_minutes: 10

provider:
  type: aws
  region: us-west-2

auth:
  ssh_user: ubuntu

available_node_types:
  head:
    resources: {}
    node_config:
      InstanceType: m7i.2xlarge  # 8 vCPUs: the driver, and 8 detector jobs of one CPU each
  cpu_worker:
    min_workers: 0
    max_workers: 16
    resources: {}
    node_config:
      InstanceType: c7i.4xlarge  # 16 vCPUs: 16 single-thread detector jobs at a time

head_node_type: head

# Every node gets the same lfd-nemo (CPU torch first: a bare `torch` pulls the CUDA build).
setup_commands:
  - python3 -m pip install -q "torch==2.13.0" --index-url https://download.pytorch.org/whl/cpu
  - python3 -m pip install -q "lfd-nemo[ray,lerobot]"
