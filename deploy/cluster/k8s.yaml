# A tadpo fleet on Kubernetes over mutual TLS: one learner (Deployment + Service on 7447) and student and teacher
# actor Deployments; docs/DEPLOY.md has the walkthrough. Before applying, build and push the image
# (deploy/cluster/Dockerfile; set `image:` to where you pushed it) and create the TLS Secret:
#   kubectl create secret generic tadpo-tls --from-file=ca.crt --from-file=tls.crt --from-file=tls.key
#   kubectl apply -f deploy/cluster/k8s.yaml
#   kubectl scale deployment/tadpo-students --replicas=8
#   kubectl exec deploy/tadpo-learner -- tadpo monitor --zenoh-config /etc/tadpo/zenoh/zenoh.json5 --json --count 3
# Checked offline by `make lint` (kubernetes-validate --strict) and tests/deploy/test_cluster_files.py.
#
# Every process reads its endpoint, run name and certificates from the ConfigMap's TADPO_* variables (flags win over
# them). Probes: each process touches a heartbeat file with every stats message (about once a second) and
# `tadpo health --heartbeat` checks its age in the container (deploy/health.py): no Zenoh session or certificate is
# needed for it, and a learner that is down leaves its actors' probes green (they keep stepping on the last weights).
# Torch and OpenMP threads come from each container's CPU request (resourceFieldRef), so the two cannot disagree.
apiVersion: v1
kind: ConfigMap
metadata:
  name: tadpo-fleet
data:
  TADPO_RUN: k8s
  # tls/: the certificate in the Secret must carry DNS:tadpo-learner (the Service's name) in its subjectAltName
  TADPO_ENDPOINT: tls/tadpo-learner:7447
  TADPO_TLS_CA: /etc/tadpo/tls/ca.crt
  TADPO_TLS_CERT: /etc/tadpo/tls/tls.crt
  TADPO_TLS_KEY: /etc/tadpo/tls/tls.key
  STUDENT_ENV: tadpo/OffRoad-hybrid-student-v0
  TEACHER_ENV: tadpo/OffRoad-hybrid-teacher-v0
  TEACHER: mppi
---
apiVersion: v1
kind: ConfigMap
metadata:
  name: tadpo-zenoh
data:
  # Links to the learner are to its Service name, which the certificate names; links that gossip opens between pods
  # (a monitor hearing an actor) are to pod IPs, which no certificate can list in advance. Mutual TLS still admits
  # only holders of a certificate signed by the fleet's CA.
  zenoh.json5: |
    {transport: {link: {tls: {verify_name_on_connect: false}}}}
---
apiVersion: v1
kind: Service
metadata:
  name: tadpo-learner
spec:
  selector: {app: tadpo-learner}
  ports: [{name: zenoh, port: 7447, targetPort: zenoh}]
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: tadpo-runs
spec:
  accessModes: [ReadWriteOnce]
  resources: {requests: {storage: 5Gi}}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: tadpo-learner
spec:
  replicas: 1
  strategy: {type: Recreate}  # one learner per run, and the volume is ReadWriteOnce
  selector: {matchLabels: {app: tadpo-learner}}
  template:
    metadata: {labels: {app: tadpo-learner}}
    spec:
      # SIGTERM cuts a running update short, then the learner writes its final checkpoint (policy, optimizer and
      # teacher buffer, a few hundred MB at most) atomically: 30 s could kill it mid-write on a slow volume
      terminationGracePeriodSeconds: 180
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      containers:
        - name: learner
          image: tadpo:0.1.0  # pinned: the same code on every restart; IfNotPresent then never re-pulls it
          imagePullPolicy: IfNotPresent
          envFrom: [{configMapRef: {name: tadpo-fleet}}]
          env:
            - name: OMP_NUM_THREADS
              valueFrom: {resourceFieldRef: {containerName: learner, resource: requests.cpu, divisor: "1"}}
          # --resume only once a checkpoint exists: the first start begins a new run, a rescheduled one continues it
          command: ["sh", "-c"]
          args:
            - >-
              R=""; [ -f "/runs/$TADPO_RUN/latest.pt" ] && R=--resume;
              exec tadpo learner --env "$STUDENT_ENV" --algo tadpo --p 0.5 --listen tls/0.0.0.0:7447
              --checkpoint-dir "/runs/$TADPO_RUN" --torch-threads "$OMP_NUM_THREADS"
              --zenoh-config /etc/tadpo/zenoh/zenoh.json5 --heartbeat /tmp/tadpo/heartbeat $R
          ports: [{name: zenoh, containerPort: 7447}]
          resources:  # requests = limits: Guaranteed QoS, the last pod a node evicts
            requests: {cpu: "2", memory: 4Gi}
            limits: {cpu: "2", memory: 4Gi}
          startupProbe:  # making the env and loading a checkpoint come before the first stats
            exec: {command: ["tadpo", "health", "--heartbeat", "/tmp/tadpo/heartbeat", "--max-age", "60"]}
            periodSeconds: 10
            timeoutSeconds: 10
            failureThreshold: 30
          readinessProbe:  # the Service sends actors here only while the learner reports
            exec: {command: ["tadpo", "health", "--heartbeat", "/tmp/tadpo/heartbeat", "--max-age", "30"]}
            periodSeconds: 10
            timeoutSeconds: 10
          livenessProbe:  # stats stopped for minutes: hung; a restart resumes from the last checkpoint
            exec: {command: ["tadpo", "health", "--heartbeat", "/tmp/tadpo/heartbeat", "--max-age", "120"]}
            periodSeconds: 30
            timeoutSeconds: 10
            failureThreshold: 3
          securityContext: {allowPrivilegeEscalation: false, capabilities: {drop: [ALL]}}
          volumeMounts:
            - {name: runs, mountPath: /runs}
            - {name: tls, mountPath: /etc/tadpo/tls, readOnly: true}
            - {name: zenoh, mountPath: /etc/tadpo/zenoh, readOnly: true}
      volumes:
        - {name: runs, persistentVolumeClaim: {claimName: tadpo-runs}}
        - {name: tls, secret: {secretName: tadpo-tls, defaultMode: 0440}}  # group-readable: fsGroup 10001
        - {name: zenoh, configMap: {name: tadpo-zenoh}}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: tadpo-students
spec:
  replicas: 4
  selector: {matchLabels: {app: tadpo-student}}
  template:
    metadata: {labels: {app: tadpo-student}}
    spec:
      terminationGracePeriodSeconds: 30  # an actor finishes its step and closes its session: seconds
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      containers:
        - name: actor
          image: tadpo:0.1.0
          imagePullPolicy: IfNotPresent
          envFrom: [{configMapRef: {name: tadpo-fleet}}]
          env:
            - name: POD_NAME  # the actor id: unique, and a valid key-expression chunk
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
            - name: OMP_NUM_THREADS
              valueFrom: {resourceFieldRef: {containerName: actor, resource: requests.cpu, divisor: "1"}}
          args: ["actor", "--role", "student", "--id", "$(POD_NAME)", "--env", "$(STUDENT_ENV)",
                 "--zenoh-config", "/etc/tadpo/zenoh/zenoh.json5", "--heartbeat", "/tmp/tadpo/heartbeat"]
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {cpu: "1", memory: 2Gi}
          startupProbe:  # no stats before the first weights: allow the actor's --weights-timeout (300 s)
            exec: {command: ["tadpo", "health", "--heartbeat", "/tmp/tadpo/heartbeat", "--max-age", "60"]}
            periodSeconds: 10
            timeoutSeconds: 10
            failureThreshold: 36
          readinessProbe:
            exec: {command: ["tadpo", "health", "--heartbeat", "/tmp/tadpo/heartbeat", "--max-age", "30"]}
            periodSeconds: 15
            timeoutSeconds: 10
          livenessProbe:
            exec: {command: ["tadpo", "health", "--heartbeat", "/tmp/tadpo/heartbeat", "--max-age", "120"]}
            periodSeconds: 30
            timeoutSeconds: 10
            failureThreshold: 3
          securityContext: {allowPrivilegeEscalation: false, capabilities: {drop: [ALL]}}
          volumeMounts:
            - {name: tls, mountPath: /etc/tadpo/tls, readOnly: true}
            - {name: zenoh, mountPath: /etc/tadpo/zenoh, readOnly: true}
      volumes:
        - {name: tls, secret: {secretName: tadpo-tls, defaultMode: 0440}}
        - {name: zenoh, configMap: {name: tadpo-zenoh}}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: tadpo-teachers
spec:
  replicas: 2
  selector: {matchLabels: {app: tadpo-teacher}}
  template:
    metadata: {labels: {app: tadpo-teacher}}
    spec:
      terminationGracePeriodSeconds: 30
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      containers:
        - name: actor
          image: tadpo:0.1.0
          imagePullPolicy: IfNotPresent
          envFrom: [{configMapRef: {name: tadpo-fleet}}]
          env:
            - name: POD_NAME
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
            - name: OMP_NUM_THREADS
              valueFrom: {resourceFieldRef: {containerName: actor, resource: requests.cpu, divisor: "1"}}
          # --wait-for-weights: R is discounted with the learner's gamma, which comes with its weights
          args: ["actor", "--role", "teacher", "--teacher", "$(TEACHER)", "--wait-for-weights", "--id", "$(POD_NAME)",
                 "--env", "$(TEACHER_ENV)", "--zenoh-config", "/etc/tadpo/zenoh/zenoh.json5",
                 "--heartbeat", "/tmp/tadpo/heartbeat"]
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {cpu: "1", memory: 2Gi}
          startupProbe:
            exec: {command: ["tadpo", "health", "--heartbeat", "/tmp/tadpo/heartbeat", "--max-age", "60"]}
            periodSeconds: 10
            timeoutSeconds: 10
            failureThreshold: 36
          readinessProbe:
            exec: {command: ["tadpo", "health", "--heartbeat", "/tmp/tadpo/heartbeat", "--max-age", "30"]}
            periodSeconds: 15
            timeoutSeconds: 10
          livenessProbe:
            exec: {command: ["tadpo", "health", "--heartbeat", "/tmp/tadpo/heartbeat", "--max-age", "120"]}
            periodSeconds: 30
            timeoutSeconds: 10
            failureThreshold: 3
          securityContext: {allowPrivilegeEscalation: false, capabilities: {drop: [ALL]}}
          volumeMounts:
            - {name: tls, mountPath: /etc/tadpo/tls, readOnly: true}
            - {name: zenoh, mountPath: /etc/tadpo/zenoh, readOnly: true}
      volumes:
        - {name: tls, secret: {secretName: tadpo-tls, defaultMode: 0440}}
        - {name: zenoh, configMap: {name: tadpo-zenoh}}
