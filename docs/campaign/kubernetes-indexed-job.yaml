# A cmor-hil campaign as a Kubernetes Indexed Job: each pod runs the share its
# JOB_COMPLETION_INDEX names (0-based, so K = index + 1 of N = completions) into a shared
# volume; once the job has completed, the merge Job joins the shares.
#
#   kubectl apply -f kubernetes-indexed-job.yaml        # both Jobs; the merge waits for the shares
#
# The image holds the `harness` binary on its PATH and the scenarios under /cmor-hil
# (e.g. `cargo build --release -p cmor-harness` and `COPY scenarios /cmor-hil/scenarios`).
# Checked by harness/tests/campaign.rs, which runs each pod's command with the index
# Kubernetes would give it.
apiVersion: batch/v1
kind: Job
metadata:
  name: cmor-hil-campaign
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  # A share is deterministic: retrying it would give the same runs again.
  backoffLimitPerIndex: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: share
          image: registry.example.com/cmor-hil:latest
          workingDir: /cmor-hil
          env:
            - name: SHARES
              value: "4"
          command: ["/bin/sh", "-c"]
          # Exit status 1 (runs failed, their share written) is for the merge to report, so
          # that the Job completes; 2 (an error: no share written) fails the pod.
          args:
            - >-
              harness campaign scenarios
              --partition "$((JOB_COMPLETION_INDEX + 1))/$SHARES"
              --out "results/share-$((JOB_COMPLETION_INDEX + 1))";
              status=$?; test "$status" -le 1
          volumeMounts:
            - name: results
              mountPath: /cmor-hil/results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: cmor-hil-results
---
apiVersion: batch/v1
kind: Job
metadata:
  name: cmor-hil-campaign-merge
spec:
  template:
    spec:
      restartPolicy: Never
      initContainers:
        # Waits until every index of the share Job has completed (its service account needs
        # `get` and `watch` on jobs).
        - name: wait-for-shares
          image: bitnami/kubectl:latest
          command: ["kubectl", "wait", "--for=condition=Complete", "--timeout=24h", "job/cmor-hil-campaign"]
      containers:
        - name: merge
          image: registry.example.com/cmor-hil:latest
          workingDir: /cmor-hil
          command: ["/bin/sh", "-c"]
          args:
            # Exit status 1 when any run failed: the Job's pod then shows it.
            - harness campaign merge results/share-*/campaign.json --out results/campaign
          volumeMounts:
            - name: results
              mountPath: /cmor-hil/results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: cmor-hil-results
