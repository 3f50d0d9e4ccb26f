//! A written plan on a shared cluster: what each job asks for, and the engine files that carry
//! it (a Slurm job array with a datasets job before it, a Kubernetes Indexed Job).
//!
//! [`ClusterSpec`] is what `driftfuse compare --plan` is told (`--cpus-per-task 2 --mem 8G
//! --time 02:00:00 --max-parallel 64`, a partition, an image); [`ClusterSpec::check`] turns it
//! into [`ClusterParams`], the only form the writers take, so a script never holds a value Slurm
//! or Kubernetes would refuse at submission.
//!
//! Both engines run a cell the same way:
//! 1. a cell whose folder `cells/KEY` is complete exits at once (`cell KEY already complete`),
//!    so resubmitting the array, or re-applying the Job, computes only what is missing;
//! 2. where the plan's tool identity names the executable's hash (the CLI's does), a worker
//!    whose `driftfuse` hashes otherwise exits 3 without writing: its cells would be filed
//!    under keys that promise another build;
//! 3. the simulated datasets the cell reads are made by `driftfuse compare --prepare DIR
//!    --index I` under one lock (`flock DIR/datasets/.lock`), so no two tasks ever simulate the
//!    same file at once. On Slurm a datasets job (`slurm-datasets.sh`) makes every dataset
//!    first and `submit.sh` starts the array after it (`--dependency=afterok`), so step 2 is a
//!    no-op that only reads; on Kubernetes it is an init container, and the cell's container
//!    mounts `DIR/datasets` read-only;
//! 4. the cell's `driftfuse run` writes its run directory into a temporary sibling of
//!    `cells/KEY` and renames it in whole: a task killed mid-run leaves no cell (at most a
//!    `cells/.driftfuse-run-*` folder), and nothing outside `cells/` and `logs/` is written.

use crate::PipelineError;

fn bad(what: String, hint: &str) -> PipelineError {
    PipelineError::Data {
        what,
        hint: hint.into(),
    }
}

/// What each job of a plan asks the cluster for, as given (`driftfuse compare --plan` flags).
/// [`Default`] is the documented default: 2 CPUs, 8G, 2 hours, no partition (the cluster's
/// default one), at most 64 tasks at once, image `driftfuse:latest`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClusterSpec {
    /// CPUs of each task (`--cpus-per-task`, Kubernetes `requests.cpu`).
    pub cpus_per_task: u32,
    /// Memory of each task: a number with `M`, `G` or `T` (also `Mi`/`MB`...; a bare number is
    /// MiB, as in Slurm): `--mem`, Kubernetes `requests`/`limits.memory`.
    pub mem: String,
    /// Wall-time limit of each task: `[D-]HH:MM:SS` (Slurm's form) or a duration (`90min`,
    /// `2h`): `--time`, Kubernetes `activeDeadlineSeconds` of each pod.
    pub time: String,
    /// Slurm partition(s), comma-separated; `None`: the cluster's default.
    pub partition: Option<String>,
    /// Tasks running at once: the array throttle `%N`, Kubernetes `parallelism`.
    pub max_parallel: usize,
    /// The container image of the Kubernetes Job (pin it by digest: `driftfuse@sha256:...`).
    pub image: String,
}

impl Default for ClusterSpec {
    fn default() -> Self {
        ClusterSpec {
            cpus_per_task: 2,
            mem: "8G".into(),
            time: "02:00:00".into(),
            partition: None,
            max_parallel: 64,
            image: "driftfuse:latest".into(),
        }
    }
}

/// A checked [`ClusterSpec`]: memory in MiB, time in seconds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClusterParams {
    cpus_per_task: u32,
    mem_mib: u64,
    time_s: u64,
    partition: Option<String>,
    max_parallel: usize,
    image: String,
}

impl ClusterSpec {
    /// Checks every value.
    ///
    /// # Errors
    /// [`PipelineError::Data`] naming the flag: zero CPUs or parallelism, memory or time that
    /// does not parse (or is zero), a partition or image with characters a script or manifest
    /// could not carry.
    pub fn check(&self) -> Result<ClusterParams, PipelineError> {
        if self.cpus_per_task == 0 {
            return Err(bad(
                "--cpus-per-task 0".into(),
                "give at least 1 CPU per task",
            ));
        }
        if self.max_parallel == 0 {
            return Err(bad(
                "--max-parallel 0".into(),
                "give at least 1 task at once",
            ));
        }
        let partition = match &self.partition {
            None => None,
            Some(p) => {
                let ok = !p.is_empty()
                    && p.split(',').all(|w| {
                        !w.is_empty()
                            && w.chars()
                                .all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c))
                    });
                if !ok {
                    return Err(bad(
                        format!("--partition `{p}` is not a partition name"),
                        "give NAME or NAME1,NAME2 (letters, digits, _ . -)",
                    ));
                }
                Some(p.clone())
            }
        };
        let image = self.image.trim();
        if image.is_empty() || image.chars().any(|c| c.is_whitespace() || c == '"') {
            return Err(bad(
                format!("--image `{}` is not an image reference", self.image),
                "give REGISTRY/NAME:TAG or NAME@sha256:DIGEST",
            ));
        }
        Ok(ClusterParams {
            cpus_per_task: self.cpus_per_task,
            mem_mib: parse_mem_mib(&self.mem)?,
            time_s: parse_time_s(&self.time)?,
            partition,
            max_parallel: self.max_parallel,
            image: image.to_string(),
        })
    }
}

/// `8G`, `512M`, `1T`, `8Gi`, `8GB`, `8192` (MiB) → MiB.
fn parse_mem_mib(s: &str) -> Result<u64, PipelineError> {
    let err = || {
        bad(
            format!("--mem `{s}` is not an amount of memory"),
            "give a whole number with M, G or T (8G, 512M); a bare number is MiB",
        )
    };
    let t = s.trim();
    let digits = t.bytes().take_while(u8::is_ascii_digit).count();
    let n: u64 = t[..digits].parse().map_err(|_| err())?;
    let unit = t[digits..].trim().to_ascii_uppercase();
    let unit = unit
        .strip_suffix("IB")
        .or_else(|| unit.strip_suffix('B'))
        .or_else(|| unit.strip_suffix('I'))
        .unwrap_or(&unit);
    let mib = match unit {
        "" | "M" => Some(n),
        "G" => n.checked_mul(1024),
        "T" => n.checked_mul(1024 * 1024),
        _ => None,
    }
    .ok_or_else(err)?;
    if mib == 0 {
        return Err(err());
    }
    Ok(mib)
}

/// `[D-]HH:MM:SS` or a duration (`90min`, `2h`) → whole seconds (rounded up).
fn parse_time_s(s: &str) -> Result<u64, PipelineError> {
    let err = |why: String| {
        bad(
            format!("--time `{s}`: {why}"),
            "give [D-]HH:MM:SS (02:00:00, 1-12:00:00) or a duration (90min, 2h)",
        )
    };
    let t = s.trim();
    let secs = if t.contains(':') {
        let (days, hms) = match t.split_once('-') {
            Some((d, rest)) => (
                d.parse::<u64>()
                    .map_err(|_| err(format!("`{d}` is not a number of days")))?,
                rest,
            ),
            None => (0, t),
        };
        let parts: Vec<&str> = hms.split(':').collect();
        let [h, m, sec] = parts.as_slice() else {
            return Err(err("want hours, minutes and seconds".into()));
        };
        let num = |x: &str| {
            x.parse::<u64>()
                .map_err(|_| err(format!("`{x}` is not a whole number")))
        };
        let (h, m, sec) = (num(h)?, num(m)?, num(sec)?);
        if m >= 60 || sec >= 60 {
            return Err(err("minutes and seconds are below 60".into()));
        }
        days * 86_400 + h * 3600 + m * 60 + sec
    } else if t.bytes().all(|b| b.is_ascii_digit()) {
        return Err(err(
            "a bare number is minutes to Slurm and seconds to driftfuse".into(),
        ));
    } else {
        let x = driftfuse_core::duration::parse_seconds(t).map_err(|e| err(e.to_string()))?;
        x.ceil() as u64
    };
    if secs == 0 {
        return Err(err("the limit must be positive".into()));
    }
    Ok(secs)
}

impl ClusterParams {
    /// CPUs per task.
    pub fn cpus_per_task(&self) -> u32 {
        self.cpus_per_task
    }

    /// Memory per task in MiB.
    pub fn mem_mib(&self) -> u64 {
        self.mem_mib
    }

    /// Wall-time limit per task in seconds.
    pub fn time_s(&self) -> u64 {
        self.time_s
    }

    /// Tasks at once.
    pub fn max_parallel(&self) -> usize {
        self.max_parallel
    }

    /// Slurm `--mem`: `8G`, or `1536M` where it is not whole GiB.
    pub fn slurm_mem(&self) -> String {
        if self.mem_mib % 1024 == 0 {
            format!("{}G", self.mem_mib / 1024)
        } else {
            format!("{}M", self.mem_mib)
        }
    }

    /// Kubernetes quantity: `8Gi` or `1536Mi`.
    pub fn k8s_mem(&self) -> String {
        if self.mem_mib % 1024 == 0 {
            format!("{}Gi", self.mem_mib / 1024)
        } else {
            format!("{}Mi", self.mem_mib)
        }
    }

    /// Slurm `--time`: `HH:MM:SS`, or `D-HH:MM:SS` from a day on.
    pub fn slurm_time(&self) -> String {
        let (d, r) = (self.time_s / 86_400, self.time_s % 86_400);
        let hms = format!("{:02}:{:02}:{:02}", r / 3600, r % 3600 / 60, r % 60);
        if d > 0 {
            format!("{d}-{hms}")
        } else {
            hms
        }
    }
}

/// POSIX shell lines that run job `$i` of the plan in `$PLAN` with `$DRIFTFUSE` (both set by the
/// caller): the complete-cell exit, then (with `prepare`) the locked datasets step, then (with
/// `run`) the cell's command line from jobs.txt.
fn task_lines(prepare: bool, run: bool, tool: &str) -> String {
    let mut s = String::from(
        r#"key=$(sed -n "$((i + 1))p" "$PLAN/keys.txt")
if [ -z "$key" ]; then echo "no job $i in $PLAN/keys.txt" >&2; exit 2; fi
if [ -f "$PLAN/cells/$key/report.json" ] && [ -f "$PLAN/cells/$key/manifest.json" ]; then
  echo "cell $key already complete"
  exit 0
fi
"#,
    );
    // The keys name the executable the plan was made with: a worker running another build
    // would file its cells under keys they do not belong to.
    if let Some(sha) = tool_exe_sha(tool) {
        s.push_str(&format!(
            r#"want={sha}
if command -v sha256sum >/dev/null 2>&1 && exe=$(command -v "$DRIFTFUSE"); then
  have=$(sha256sum "$exe" | cut -c1-{len})
  if [ "$have" != "$want" ]; then
    echo "$exe (sha256 $have...) is not the driftfuse this plan was made with ($want...): plan again with this binary, or run that one" >&2
    exit 3
  fi
fi
"#,
            len = sha.len()
        ));
    }
    if prepare {
        s.push_str(
            r#"# The datasets this cell reads, simulated once under one lock (after the datasets job: only checked).
if command -v flock >/dev/null 2>&1; then
  flock "$PLAN/datasets/.lock" "$DRIFTFUSE" compare --prepare "$PLAN" --index "$i"
else
  "$DRIFTFUSE" compare --prepare "$PLAN" --index "$i"
fi
"#,
        );
    }
    if run {
        s.push_str(
            r#"echo "computing cell $key"
exec /bin/sh -c "$(sed -n "$((i + 1))p" "$PLAN/jobs.txt")"
"#,
        );
    }
    s
}

/// The executable's hash prefix in a tool identity (`driftfuse 0.1.0 exe-sha256:0123abcd...`).
fn tool_exe_sha(tool: &str) -> Option<&str> {
    let sha = tool
        .split("exe-sha256:")
        .nth(1)?
        .split_whitespace()
        .next()?;
    (!sha.is_empty() && sha.bytes().all(|b| b.is_ascii_hexdigit())).then_some(sha)
}

fn sbatch_resources(c: &ClusterParams) -> String {
    let mut s = format!(
        "#SBATCH --cpus-per-task={}\n#SBATCH --mem={}\n#SBATCH --time={}\n",
        c.cpus_per_task,
        c.slurm_mem(),
        c.slurm_time()
    );
    if let Some(p) = &c.partition {
        s.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    s
}

/// slurm.sh: one array task per job (`n` jobs), `max_parallel` at once, a log per task.
pub(crate) fn slurm_script(
    dir: &str,
    exe: &str,
    n: usize,
    tool: &str,
    c: &ClusterParams,
) -> String {
    format!(
        r#"#!/bin/bash
# driftfuse compare plan: one Slurm array task per cell (line N+1 of keys.txt and jobs.txt).
# Submit:  bash {dir}/submit.sh   (the datasets job, then this array after it)
# Gather:  driftfuse compare --gather {dir}
# A task whose cell folder is complete exits at once (cells are content-addressed), so
# resubmitting the array, or one index (sbatch --array=7 ...), reruns only what is missing.
#SBATCH --job-name=driftfuse-compare
#SBATCH --array=0-{last}%{par}
{res}#SBATCH --output={dir}/logs/%A_%a.log
set -euo pipefail
PLAN={dir_q}
DRIFTFUSE={exe_q}
i="${{SLURM_ARRAY_TASK_ID:?run under sbatch, or set SLURM_ARRAY_TASK_ID}}"
{body}"#,
        last = n.saturating_sub(1),
        par = c.max_parallel,
        res = sbatch_resources(c),
        dir_q = sh_quote(dir),
        exe_q = sh_quote(exe),
        body = task_lines(true, true, tool),
    )
}

/// slurm-datasets.sh: every simulated dataset of the plan, once, before the array.
pub(crate) fn slurm_datasets_script(dir: &str, exe: &str, c: &ClusterParams) -> String {
    format!(
        r#"#!/bin/bash
# driftfuse compare plan: every simulated dataset of the plan, once, into {dir}/datasets;
# submit.sh starts the cell array (slurm.sh) after it with --dependency=afterok, so the cells
# only read the datasets.
#SBATCH --job-name=driftfuse-datasets
{res}#SBATCH --output={dir}/logs/datasets-%j.log
set -euo pipefail
PLAN={dir_q}
DRIFTFUSE={exe_q}
if command -v flock >/dev/null 2>&1; then
  exec flock "$PLAN/datasets/.lock" "$DRIFTFUSE" compare --prepare "$PLAN" -j "${{SLURM_CPUS_PER_TASK:-1}}"
fi
exec "$DRIFTFUSE" compare --prepare "$PLAN" -j "${{SLURM_CPUS_PER_TASK:-1}}"
"#,
        res = sbatch_resources(c),
        dir_q = sh_quote(dir),
        exe_q = sh_quote(exe),
    )
}

/// submit.sh: the datasets job, then the array after it; extra arguments go to both sbatch
/// calls (`--account=...`).
pub(crate) fn submit_script(dir: &str) -> String {
    format!(
        r#"#!/bin/bash
# driftfuse compare plan: submits the datasets job, then the cell array after it
# (--dependency=afterok). Arguments go to both sbatch calls (e.g. --account=NAME).
set -euo pipefail
PLAN={dir_q}
datasets=$(sbatch --parsable "$@" "$PLAN/slurm-datasets.sh")
datasets=${{datasets%%;*}}
cells=$(sbatch --parsable --dependency=afterok:"$datasets" "$@" "$PLAN/slurm.sh")
echo "datasets job $datasets; cell array ${{cells%%;*}} after it; logs in $PLAN/logs"
"#,
        dir_q = sh_quote(dir),
    )
}

fn yaml_str(s: &str) -> String {
    serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into())
}

/// k8s-indexed-job.yaml: an Indexed Job, an init container that makes the cell's datasets
/// under the lock, a cell container that reads them read-only.
pub(crate) fn k8s_manifest(
    dir: &str,
    exe: &str,
    n: usize,
    tool: &str,
    c: &ClusterParams,
) -> String {
    let head = format!(
        "set -eu\nPLAN={}\nDRIFTFUSE={}\ni=\"$JOB_COMPLETION_INDEX\"\n",
        sh_quote(dir),
        sh_quote(exe)
    );
    let init = format!("{head}{}", task_lines(true, false, tool));
    let cell = format!("{head}{}", task_lines(false, true, tool));
    let resources = format!(
        r#"          resources:
            requests:
              cpu: "{cpu}"
              memory: {mem}
            limits:
              cpu: "{cpu}"
              memory: {mem}
"#,
        cpu = c.cpus_per_task,
        mem = c.k8s_mem()
    );
    format!(
        r#"# driftfuse compare plan: a Kubernetes Indexed Job, one completion index per cell.
# The plan folder must be mounted at the same path in every pod (the PersistentVolumeClaim
# below, ReadWriteMany), and the image must hold the driftfuse binary the plan was made with
# ({tool}): pin it by digest (--image NAME@sha256:...).
# The init container makes the datasets the cell reads (once, under flock on datasets/.lock);
# the cell container mounts datasets/ read-only and writes only cells/KEY.
# Apply: kubectl apply -f k8s-indexed-job.yaml   Gather: driftfuse compare --gather {dir}
apiVersion: batch/v1
kind: Job
metadata:
  name: driftfuse-compare
  labels:
    app: driftfuse-compare
spec:
  completionMode: Indexed
  completions: {n}
  parallelism: {par}
  backoffLimitPerIndex: 2
  maxFailedIndexes: {n}
  template:
    metadata:
      labels:
        app: driftfuse-compare
    spec:
      restartPolicy: Never
      activeDeadlineSeconds: {time}
      initContainers:
        - name: datasets
          image: {image}
          command: ["/bin/sh", "-c", {init}]
{resources}          volumeMounts:
            - name: plan
              mountPath: {dir_q}
      containers:
        - name: cell
          image: {image}
          command: ["/bin/sh", "-c", {cell}]
{resources}          volumeMounts:
            - name: plan
              mountPath: {dir_q}
            - name: plan
              mountPath: {datasets_q}
              subPath: datasets
              readOnly: true
      volumes:
        - name: plan
          persistentVolumeClaim:
            claimName: driftfuse-plan
"#,
        n = n.max(1),
        par = n.clamp(1, c.max_parallel),
        time = c.time_s,
        image = yaml_str(&c.image),
        dir_q = yaml_str(dir),
        datasets_q = yaml_str(&format!("{dir}/datasets")),
        init = yaml_str(&init),
        cell = yaml_str(&cell),
    )
}

/// POSIX shell quoting of one word.
pub fn sh_quote(s: &str) -> String {
    let safe = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_./=@:+-,%".contains(c));
    if safe {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(f: impl FnOnce(&mut ClusterSpec)) -> Result<ClusterParams, PipelineError> {
        let mut s = ClusterSpec::default();
        f(&mut s);
        s.check()
    }

    #[test]
    fn defaults_are_two_cpus_8g_two_hours_64_at_once() {
        let c = params(|_| {}).expect("defaults");
        assert_eq!(
            (c.cpus_per_task(), c.mem_mib(), c.time_s(), c.max_parallel()),
            (2, 8192, 7200, 64)
        );
        assert_eq!((c.slurm_mem(), c.k8s_mem()), ("8G".into(), "8Gi".into()));
        assert_eq!(c.slurm_time(), "02:00:00");
    }

    #[test]
    fn memory_and_time_read_the_usual_forms() {
        for (m, mib) in [
            ("8G", 8192),
            ("8Gi", 8192),
            ("8GB", 8192),
            ("512M", 512),
            ("1536", 1536),
            ("1T", 1 << 20),
        ] {
            assert_eq!(params(|s| s.mem = m.into()).expect(m).mem_mib(), mib, "{m}");
        }
        let c = params(|s| s.mem = "1536M".into()).expect("1536M");
        assert_eq!(
            (c.slurm_mem(), c.k8s_mem()),
            ("1536M".into(), "1536Mi".into())
        );
        for (t, secs, slurm) in [
            ("02:00:00", 7200, "02:00:00"),
            ("1-12:30:05", 131_405, "1-12:30:05"),
            ("90min", 5400, "01:30:00"),
            ("2h", 7200, "02:00:00"),
            ("36h", 129_600, "1-12:00:00"),
        ] {
            let c = params(|s| s.time = t.into()).expect(t);
            assert_eq!((c.time_s(), c.slurm_time().as_str()), (secs, slurm), "{t}");
        }
    }

    #[test]
    fn bad_values_name_the_flag() {
        type Case = (fn(&mut ClusterSpec), &'static str);
        let cases: [Case; 11] = [
            (|s| s.mem = "lots".into(), "--mem"),
            (|s| s.mem = "0G".into(), "--mem"),
            (|s| s.mem = "8X".into(), "--mem"),
            (|s| s.time = "120".into(), "bare number"),
            (|s| s.time = "1:99:00".into(), "below 60"),
            (|s| s.time = "1:00".into(), "hours, minutes"),
            (|s| s.time = "0s".into(), "--time"),
            (|s| s.cpus_per_task = 0, "--cpus-per-task"),
            (|s| s.max_parallel = 0, "--max-parallel"),
            (|s| s.partition = Some("a b".into()), "--partition"),
            (|s| s.image = "x y".into(), "--image"),
        ];
        for (f, want) in cases {
            let e = params(f).expect_err(want).to_string();
            assert!(e.contains(want), "{want}: {e}");
        }
    }

    #[test]
    fn the_slurm_script_carries_throttle_resources_and_per_task_logs() {
        let c = params(|s| {
            s.cpus_per_task = 4;
            s.mem = "1536M".into();
            s.time = "90min".into();
            s.partition = Some("short,long".into());
            s.max_parallel = 3;
        })
        .expect("params");
        let s = slurm_script(
            "/p lan",
            "/opt/driftfuse",
            10,
            "driftfuse 0.1.0 exe-sha256:00ff",
            &c,
        );
        for want in [
            "#SBATCH --array=0-9%3\n",
            "#SBATCH --cpus-per-task=4\n",
            "#SBATCH --mem=1536M\n",
            "#SBATCH --time=01:30:00\n",
            "#SBATCH --partition=short,long\n",
            "#SBATCH --output=/p lan/logs/%A_%a.log\n",
            "PLAN='/p lan'\n",
            "DRIFTFUSE=/opt/driftfuse\n",
            "already complete",
            r#"flock "$PLAN/datasets/.lock" "$DRIFTFUSE" compare --prepare "$PLAN" --index "$i""#,
            "want=00ff\n",
        ] {
            assert!(s.contains(want), "{want}:\n{s}");
        }
        let d = slurm_datasets_script("/p", "driftfuse", &c);
        assert!(
            d.contains("#SBATCH --mem=1536M\n") && d.contains("--prepare"),
            "{d}"
        );
        assert!(submit_script("/p").contains("--dependency=afterok:"));
        let no_part = slurm_script("/p", "driftfuse", 1, "test", &params(|_| {}).expect("d"));
        assert!(!no_part.contains("--partition"), "{no_part}");
        assert!(
            !no_part.contains("want="),
            "no executable hash, no check: {no_part}"
        );
        assert!(no_part.contains("#SBATCH --array=0-0%64\n"), "{no_part}");
    }

    #[test]
    fn the_k8s_manifest_carries_the_same_numbers() {
        let c = params(|s| {
            s.cpus_per_task = 4;
            s.mem = "3G".into();
            s.time = "01:00:00".into();
            s.max_parallel = 3;
            s.image = "driftfuse@sha256:abc".into();
        })
        .expect("params");
        let m = k8s_manifest("/plan", "driftfuse", 10, "driftfuse 0.1.0", &c);
        for want in [
            "completions: 10\n",
            "parallelism: 3\n",
            "maxFailedIndexes: 10\n",
            "activeDeadlineSeconds: 3600\n",
            "cpu: \"4\"\n",
            "memory: 3Gi\n",
            "image: \"driftfuse@sha256:abc\"\n",
            "subPath: datasets\n",
            "readOnly: true\n",
            "JOB_COMPLETION_INDEX",
        ] {
            assert!(m.contains(want), "{want}:\n{m}");
        }
        // Fewer cells than the throttle: parallelism is the cell count.
        assert!(k8s_manifest("/plan", "driftfuse", 2, "t", &c).contains("parallelism: 2\n"));
    }
}
