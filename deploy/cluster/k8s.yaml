# A tadpo fleet on Kubernetes: one learner (Deployment + Service on 7447), student and teacher actor Deployments.
# Scale the teacher/student ratio with kubectl:
#   kubectl apply -f deploy/cluster/k8s.yaml
#   kubectl scale deployment/tadpo-students --replicas=8
#   kubectl scale deployment/tadpo-teachers --replicas=4
#   kubectl run -it --rm monitor --image=tadpo:latest -- monitor --run k8s --connect tcp/tadpo-learner:7447
# Actor ids are the pod names (unique, and valid key-expression chunks). The learner checkpoints to a volume and
# is started with --resume so a rescheduled learner continues its run.
apiVersion: v1
kind: Service
metadata: {name: tadpo-learner}
spec:
  selector: {app: tadpo-learner}
  ports: [{name: zenoh, port: 7447, targetPort: 7447}]
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata: {name: tadpo-runs}
spec:
  accessModes: [ReadWriteOnce]
  resources: {requests: {storage: 5Gi}}
---
apiVersion: apps/v1
kind: Deployment
metadata: {name: tadpo-learner}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector: {matchLabels: {app: tadpo-learner}}
  template:
    metadata: {labels: {app: tadpo-learner}}
    spec:
      containers:
        - name: learner
          image: tadpo:latest
          # --resume only once a checkpoint exists: the first start begins a new run
          command: ["sh", "-c"]
          args:
            - >-
              R=""; [ -f /runs/k8s/latest.pt ] && R=--resume;
              exec tadpo learner --run k8s --env tadpo/OffRoad-hybrid-student-v0 --algo tadpo --p 0.5
              --listen tcp/0.0.0.0:7447 --checkpoint-dir /runs/k8s $R
          ports: [{containerPort: 7447}]
          resources: {requests: {cpu: "2", memory: 4Gi}}
          volumeMounts: [{name: runs, mountPath: /runs}]
      volumes: [{name: runs, persistentVolumeClaim: {claimName: tadpo-runs}}]
---
apiVersion: apps/v1
kind: Deployment
metadata: {name: tadpo-students}
spec:
  replicas: 4
  selector: {matchLabels: {app: tadpo-student}}
  template:
    metadata: {labels: {app: tadpo-student}}
    spec:
      containers:
        - name: actor
          image: tadpo:latest
          env: [{name: POD_NAME, valueFrom: {fieldRef: {fieldPath: metadata.name}}}]
          args: ["actor", "--role", "student", "--id", "$(POD_NAME)", "--run", "k8s",
                 "--env", "tadpo/OffRoad-hybrid-student-v0", "--connect", "tcp/tadpo-learner:7447",
                 "--listen", "tcp/0.0.0.0:0"]
          resources: {requests: {cpu: "1", memory: 1Gi}}
---
apiVersion: apps/v1
kind: Deployment
metadata: {name: tadpo-teachers}
spec:
  replicas: 2
  selector: {matchLabels: {app: tadpo-teacher}}
  template:
    metadata: {labels: {app: tadpo-teacher}}
    spec:
      containers:
        - name: actor
          image: tadpo:latest
          env: [{name: POD_NAME, valueFrom: {fieldRef: {fieldPath: metadata.name}}}]
          args: ["actor", "--role", "teacher", "--teacher", "mppi", "--id", "$(POD_NAME)", "--run", "k8s",
                 "--env", "tadpo/OffRoad-hybrid-teacher-v0", "--connect", "tcp/tadpo-learner:7447",
                 "--listen", "tcp/0.0.0.0:0"]
          resources: {requests: {cpu: "1", memory: 1Gi}}
