#!/usr/bin/env python3
"""Builds fuzz/corpus/<target>/ (the libFuzzer seed corpora) from the repository's own data.

Run from anywhere: `python3 fuzz/seed.py` (or `just fuzz-seed`). It only copies and writes
files under fuzz/corpus/ (git-ignored; the fuzzer grows it there). Sources:

- mcap_indexed, mcap_streamed: every .mcap under tests/data/mcap (the upstream conformance
  files, the crate's test files and the RLG fixtures) up to 256 KiB, and tests/data/fuzz
  (the reproducers of issue 12).
- ros2msg_cdr: each schema in schemas/ros2msg with a CDR message for it (little and big endian,
  and XCDR2), and one synthetic schema with sequences, bounded sequences, strings and fixed
  arrays; input layout `name NUL schema NUL message`.
- feature_expr: every feature, term and define in pipelines/*.toml and the grammar's examples.
- dataset_spec: pipelines/datasets/*.toml.  pipeline_toml: pipelines/*.toml.
- model_json: fuzz/seeds/model_json/*.json (small artifacts and a run model file, committed:
  tests/data holds no model.json).
- series_table: the Parquet files of crates/driftfuse-allan/tests/data (pyarrow's, and the
  mutant polars panics on) and the text tables of tests/data/allan up to 64 KiB.
"""
import hashlib
import pathlib
import shutil
import struct
import tomllib

FUZZ = pathlib.Path(__file__).resolve().parent
ROOT = FUZZ.parent
CORPUS = FUZZ / "corpus"
MAX_MCAP = 256 * 1024


def put(target, data, name=None):
    d = CORPUS / target
    d.mkdir(parents=True, exist_ok=True)
    if isinstance(data, str):
        data = data.encode()
    name = name or hashlib.sha1(data).hexdigest()
    (d / name).write_bytes(data)


class Cdr:
    """Just enough of a CDR writer for the seeds (alignment relative to the end of the header)."""

    def __init__(self, kind=1, align8=8):
        self.big = kind in (0, 6)
        self.head = bytes([0, kind, 0, 0])
        self.body = bytearray()
        self.align8 = align8

    def _align(self, n):
        n = min(n, self.align8)
        while len(self.body) % n:
            self.body.append(0)

    def prim(self, fmt, v):
        size = struct.calcsize(fmt)
        self._align(size)
        self.body += struct.pack((">" if self.big else "<") + fmt, v)
        return self

    def string(self, s):
        b = s.encode() + b"\0"
        self.prim("I", len(b))
        self.body += b
        return self

    def bytes(self):
        return self.head + bytes(self.body)


def header(c, sec=1700000000, nsec=250000000, frame="cavity_a"):
    c.prim("i", sec).prim("I", nsec).string(frame)


def cdr_messages(kind, align8):
    msgs = {}
    msgs["Float64"] = Cdr(kind, align8).prim("d", 1.25).bytes()
    msgs["GyroPulses"] = Cdr(kind, align8).prim("q", -42).prim("Q", 10_000_000).bytes()
    msgs["CompensatedRate"] = (
        Cdr(kind, align8).prim("d", 0.5).prim("d", -0.01).prim("Q", 1_000_000_000).bytes()
    )
    c = Cdr(kind, align8)
    header(c)
    c.prim("d", 23.5).prim("d", 0.0)
    msgs["Temperature"] = c.bytes()
    c = Cdr(kind, align8)
    header(c, frame="imu")
    for v in [0.0, 0.0, 0.0, 1.0] + [-1.0] + [0.0] * 8 + [0.0, 0.0, 3.6e-5] + [0.0] * 9:
        c.prim("d", v)
    for v in [0.0, 0.0, 0.0] + [-1.0] + [0.0] * 8:
        c.prim("d", v)
    msgs["Imu"] = c.bytes()
    return msgs


NAMES = {
    "Float64": "std_msgs/msg/Float64",
    "GyroPulses": "driftfuse_msgs/msg/GyroPulses",
    "CompensatedRate": "driftfuse_msgs/msg/CompensatedRate",
    "Temperature": "sensor_msgs/msg/Temperature",
    "Imu": "sensor_msgs/msg/Imu",
}

SYNTHETIC = """# every shape the decoder knows
bool flag
int8[3] small
uint16 u16
string label
float64[] samples
int32[<=4] bounded
string[<=2] names
p/Inner[2] pair
p/Inner[] inners
uint64 DEFAULT_CONST=7
================================================================================
MSG: p/Inner
float32 a
int64 b
"""


def synthetic_message(kind, align8):
    c = Cdr(kind, align8)
    c.prim("B", 1)
    for v in (1, -2, 3):
        c.prim("b", v)
    c.prim("H", 7).string("x")
    c.prim("I", 3)
    for v in (1.0, 2.0, 3.0):
        c.prim("d", v)
    c.prim("I", 2).prim("i", 5).prim("i", -5)
    c.prim("I", 1).string("n")
    for _ in range(2):
        c.prim("f", 0.5).prim("q", 9)
    c.prim("I", 1).prim("f", 1.5).prim("q", -9)
    return c.bytes()


def main():
    if CORPUS.exists():
        shutil.rmtree(CORPUS)

    for base in [ROOT / "tests/data/mcap", ROOT / "tests/data/fuzz"]:
        for f in sorted(base.rglob("*.mcap")):
            if f.stat().st_size <= MAX_MCAP:
                for t in ("mcap_indexed", "mcap_streamed"):
                    put(t, f.read_bytes())

    for kind, align8 in ((1, 8), (0, 8), (7, 4)):
        msgs = cdr_messages(kind, align8)
        for short, data in msgs.items():
            schema = (ROOT / "schemas/ros2msg" / f"{short}.msg").read_bytes()
            put("ros2msg_cdr", NAMES[short].encode() + b"\0" + schema + b"\0" + data)
        put("ros2msg_cdr", b"p/Root\0" + SYNTHETIC.encode() + b"\0" + synthetic_message(kind, align8))

    exprs = {
        "T_a", "mean(T_a, T_b)", "T_a^2", "pow(T_a,2)", "d/dt(T_a)@10min",
        "d/dt(mean(T_a,T_b))@1h", "grad(T_a,T_b)", "lag(I, 30s)", "T_a*I",
        "-(T_a - 2.5) / v", "1.5e-3*T_a + 2E2", "from_start(v)", "lag(d/dt(T)@1.5s, 250ms)",
    }
    pipelines = sorted((ROOT / "pipelines").glob("*.toml"))
    for p in pipelines:
        put("pipeline_toml", p.read_bytes(), p.name)
        spec = tomllib.loads(p.read_text())
        exprs.update(spec.get("define", {}).values())
        for m in spec.get("models", {}).values():
            exprs.update(m.get("features", []))
            exprs.update(m.get("terms", []))
            for member in m.get("members", []):
                if isinstance(member, dict):
                    exprs.update(member.get("features", []))
    for e in sorted(exprs):
        if isinstance(e, str):
            put("feature_expr", e)

    for d in sorted((ROOT / "pipelines/datasets").glob("*.toml")):
        put("dataset_spec", d.read_bytes(), d.name)

    for m in sorted((FUZZ / "seeds/model_json").glob("*.json")):
        put("model_json", m.read_bytes(), m.name)

    for f in sorted((ROOT / "crates/driftfuse-allan/tests/data").glob("*.parquet")):
        put("series_table", f.read_bytes(), f.name)
    for f in sorted((ROOT / "tests/data/allan").rglob("*")):
        if f.is_file() and f.suffix.lower() in (".txt", ".dat", ".csv") and f.stat().st_size <= 65536:
            put("series_table", f.read_bytes())

    for t in sorted(CORPUS.iterdir()):
        n = sum(1 for _ in t.iterdir())
        size = sum(f.stat().st_size for f in t.iterdir())
        print(f"{t.name:14} {n:4} files {size:9} bytes")


if __name__ == "__main__":
    main()
