#!/usr/bin/env python3
"""Validates corral's Kubernetes manifests (deploy/k8s) without a cluster.

    python3 deploy/k8s/check.py                 # every rendering: exit 0 or name each problem
    python3 deploy/k8s/check.py --self-test     # broken manifests must be caught, rule by rule
    python3 deploy/k8s/check.py --smoke         # with a built binary: run the manifests' roles
                                                # and probes on loopback until every probe passes

What it checks, for the base (`kubectl apply -k deploy/k8s`), every overlay, and the base with
every component at once, each rendered by `kubectl kustomize` (with placeholder files for
generated inputs that are absent, such as the TLS certificates):

* schema: every resource against the Kubernetes OpenAPI schemas, offline and strict (unknown
  fields are errors), with the pinned PyPI package `kubernetes-validate`;
* cross-references a schema cannot see: workload selectors match their pod templates; every
  Service, PodDisruptionBudget and NetworkPolicy selects some workload, on ports it declares;
  StatefulSets name their headless Service; the HorizontalPodAutoscaler's target exists; every
  ConfigMap, Secret, key and claim a volume or env entry uses exists; every mount has a volume;
  `$(VAR)` in args is defined;
* the bus: every client role (and every probe) connects only to the router Service, on the
  router's port and scheme (tcp/ or tls/); no peer mode, no multicast scouting, no listening
  client; the config files the pods mount say the same ([bus] mode "client", explicit because
  a [bus] without `mode` is peer mode); plain tcp/ beyond loopback only with `--insecure`
  (or CORRAL_INSECURE), which is off wherever every link is tls/; under TLS every invocation
  finds the CA, certificate and key of its identity (a worker's is `worker-<id>`, so each
  worker has a fixed id and is no replica), certificates carry the identity as common name,
  the router's names the host clients dial, and the router's access control admits exactly
  the coordinator's operators and the workers that run;
* the roles: single coordinator, archiver and router; worker ids from the pod name; the
  coordinator's state and the archiver's dataset on claims, the worker spool on a writable
  volume at least as large as spool_max_bytes; only the archiver mounts the dataset (the
  dataset-reader tool read-only);
* the pods: the corral image (any registry, `imagePullPolicy` not Always for `:latest`), non-root,
  read-only root filesystem, no capabilities, no privilege escalation, requests and limits,
  probes that exec the corral binary (no shell in the image) or use TCP/HTTP;
* the files: every file in deploy/k8s is used by a kustomization (or is a tool);
* with a built corral binary (target/debug or target/release, or --binary): every flag given to
  each role, and to `corral status` in probes, is one `corral <role> --help` lists; the config
  files parse with corral's own parser. Without one this part is skipped with a notice;
* with deploy/Dockerfile present: its USER and ENTRYPOINT agree with runAsUser and the probes'
  binary path.

Exit status: 0 when nothing is wrong, 1 when something is (each problem on its own line:
rendering, file, Kind/name, [rule], what is wrong), 2 when the check itself cannot run.
"""

from __future__ import annotations

import argparse
import base64
import copy
import os
import posixpath
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import yaml

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
KUBE_VERSION = "1.30"
# The PyPI package that holds the schemas; CI pins it (README.md).
KUBERNETES_VALIDATE = "kubernetes-validate==1.37.0"

NAMESPACE = "corral"
ROUTER_SERVICE = "router"
ROUTER_HOSTS = {
    ROUTER_SERVICE,
    f"{ROUTER_SERVICE}.{NAMESPACE}",
    f"{ROUTER_SERVICE}.{NAMESPACE}.svc",
    f"{ROUTER_SERVICE}.{NAMESPACE}.svc.cluster.local",
}
# Where the image keeps the binary (exec probes run it by path: there is no shell). Checked
# against deploy/Dockerfile's ENTRYPOINT when that file exists.
CORRAL_BIN = "/usr/local/bin/corral"
IMAGE_NAME = "corral"
# Roles that are Zenoh clients of the router, and what runs as a probe (`health <target>`).
CLIENT_ROLES = {"coordinator", "worker", "archiver", "gateway", "teleop", "bots", "status",
                "health"}
SERVER_ROLES = {"router"}
ROLES = CLIENT_ROLES | SERVER_ROLES
HEALTH_TARGETS = {"router", "coordinator", "archiver", "worker", "http"}
# The TLS identity a role uses without --identity (crates/corral-cli/src/config.rs); a worker's
# is `worker-<id>` (WORKER_PREFIX); probes and `status` have none and must name one.
DEFAULT_IDENTITY = {"router": "router", "coordinator": "coordinator", "archiver": "archiver",
                    "gateway": "gateway"}
WORKER_PREFIX = "worker-"
# Values CORRAL_INSECURE reads as on (clap's BoolishValueParser).
TRUTHY = {"y", "yes", "t", "true", "on", "1"}
# Flags that take a value (from crates/corral-cli/src/args.rs and gateway_cmd.rs), used to
# read the arguments; with a binary its --help output is used instead.
VALUE_FLAGS = {
    "config", "robots", "mode", "connect", "listen", "zenoh-config", "id", "capacity", "out",
    "timeout-s", "operator", "token", "skill", "style", "proficiency", "reaction-delay",
    "episodes", "mapping", "latency-warning-ms", "max-fps", "log", "replay", "dataset", "loop",
    "max-connections", "tls-dir", "identity", "acl-operator", "acl-worker", "path",
    "join-timeout-s",
}
WORKLOAD_KINDS = {"Deployment", "StatefulSet", "DaemonSet", "Job", "Pod"}
CLUSTER_SCOPED = {"Namespace", "ClusterRole", "ClusterRoleBinding", "PersistentVolume",
                  "StorageClass", "CustomResourceDefinition"}
# Files in deploy/k8s that no kustomization needs to name.
NOT_MANIFESTS = {"check.py", "README.md", ".gitignore"}
TOOLS_DIR = "tools"


# ----------------------------------------------------------------------------- reporting


@dataclass
class Problem:
    rendering: str
    where: str
    obj: str
    rule: str
    message: str

    def __str__(self) -> str:
        return f"[{self.rendering}] {self.where}: {self.obj}: [{self.rule}] {self.message}"


@dataclass
class Report:
    problems: list[Problem] = field(default_factory=list)
    notices: list[str] = field(default_factory=list)
    quiet: bool = False

    def note(self, text: str) -> None:
        if text not in self.notices:
            self.notices.append(text)
            if not self.quiet:
                print(f"note: {text}")


# ----------------------------------------------------------------------------- small helpers


def kind_name(res: dict) -> str:
    return f"{res.get('kind', '?')}/{(res.get('metadata') or {}).get('name', '?')}"


def labels_match(selector: dict | None, labels: dict | None) -> bool:
    """A LabelSelector (matchLabels + matchExpressions) against a label map."""
    if selector is None:
        return False
    labels = labels or {}
    for k, v in (selector.get("matchLabels") or {}).items():
        if labels.get(k) != v:
            return False
    for expr in selector.get("matchExpressions") or []:
        key, op, values = expr.get("key"), expr.get("operator"), expr.get("values") or []
        if op == "In" and labels.get(key) not in values:
            return False
        if op == "NotIn" and labels.get(key) in values:
            return False
        if op == "Exists" and key not in labels:
            return False
        if op == "DoesNotExist" and key in labels:
            return False
    return True


def map_selects(selector: dict | None, labels: dict | None) -> bool:
    """A Service's plain map selector."""
    if not selector:
        return False
    labels = labels or {}
    return all(labels.get(k) == v for k, v in selector.items())


_QUANTITY = re.compile(r"^([0-9.]+)([KMGTPE]i?|[kmun]|e[0-9]+)?$")
_FACTORS = {"": 1, "k": 1e3, "K": 1e3, "M": 1e6, "G": 1e9, "T": 1e12, "P": 1e15, "E": 1e18,
            "Ki": 2**10, "Mi": 2**20, "Gi": 2**30, "Ti": 2**40, "Pi": 2**50, "Ei": 2**60,
            "m": 1e-3, "u": 1e-6, "n": 1e-9}


def quantity_bytes(q) -> float | None:
    m = _QUANTITY.match(str(q))
    if not m:
        return None
    suffix = m.group(2) or ""
    if suffix.startswith("e"):
        return float(m.group(1)) * 10 ** int(suffix[1:])
    return float(m.group(1)) * _FACTORS[suffix]


def replicas_of(res: dict) -> int:
    """spec.replicas as a number (1 when absent; a wrong type is the schema check's to report)."""
    value = (res.get("spec") or {}).get("replicas", 1)
    return value if isinstance(value, int) and not isinstance(value, bool) else 1


def image_parts(image: str) -> tuple[str, str | None]:
    """('corral', 'latest') from 'registry.example:5000/team/corral:latest'."""
    ref = image.split("@", 1)[0]
    last = ref.rsplit("/", 1)[-1]
    name, _, tag = last.partition(":")
    if "@" in image:
        return name, None
    return name, (tag or "latest")


def pod_spec(res: dict) -> dict | None:
    kind = res.get("kind")
    if kind == "Pod":
        return res.get("spec") or {}
    if kind in ("Deployment", "StatefulSet", "DaemonSet", "Job"):
        return ((res.get("spec") or {}).get("template") or {}).get("spec") or {}
    return None


def pod_labels(res: dict) -> dict:
    if res.get("kind") == "Pod":
        return (res.get("metadata") or {}).get("labels") or {}
    return (((res.get("spec") or {}).get("template") or {}).get("metadata") or {}).get(
        "labels") or {}


def container_ports(res: dict) -> list[dict]:
    spec = pod_spec(res) or {}
    return [p for c in spec.get("containers") or [] for p in c.get("ports") or []]


def port_declared(res: dict, port) -> bool:
    for p in container_ports(res):
        if port == p.get("name") or str(port) == str(p.get("containerPort")):
            return True
    return False


# ----------------------------------------------------------------------------- corral args


@dataclass
class CorralArgs:
    """One invocation of the corral binary, read: global flags, the role, the role's flags."""
    globals_: list[tuple[str, str | None]]
    role: str | None
    sub: str | None                      # `corral health <sub>`
    flags: list[tuple[str, str | None]]
    positionals: list[str]
    errors: list[str]

    def values(self, name: str) -> list[str]:
        return [v for n, v in self.globals_ + self.flags if n == name and v is not None]

    def has(self, name: str) -> bool:
        return any(n == name for n, _ in self.globals_ + self.flags)

    def key(self) -> str | None:
        """The help page that lists this invocation's flags: `worker`, `health router`."""
        if self.role == "health" and self.sub:
            return f"health {self.sub}"
        return self.role

    def title(self) -> str:
        return f"corral {self.key()}"


def parse_corral_args(argv: list[str], takes_value=None) -> CorralArgs:
    """`takes_value(role, flag)`: whether the flag needs a value (None: the built-in table)."""
    if takes_value is None:
        def takes_value(_role, flag):
            return flag in VALUE_FLAGS
    out = CorralArgs([], None, None, [], [], [])
    i = 0
    while i < len(argv):
        arg = str(argv[i])
        if arg.startswith("--") and len(arg) > 2:
            name, eq, value = arg[2:].partition("=")
            if not eq:
                value = None
                if takes_value(out.key(), name):
                    if i + 1 < len(argv):
                        value = str(argv[i + 1])
                        i += 1
                    else:
                        out.errors.append(f"--{name} needs a value")
            (out.flags if out.role else out.globals_).append((name, value))
        elif arg.startswith("-") and len(arg) > 1:
            # Short flags: only -v/-vv/-h exist.
            (out.flags if out.role else out.globals_).append((arg, None))
        elif out.role is None:
            out.role = arg
        elif out.role == "health" and out.sub is None:
            out.sub = arg
        else:
            out.positionals.append(arg)
        i += 1
    return out


@dataclass
class CorralHelp:
    """What a built binary accepts: `corral --help` and `corral <role> --help`."""
    binary: str
    globals_: dict[str, bool]
    roles: dict[str, dict[str, bool]]
    subcommands: set[str]


# `  -v, --verbose...`, `      --connect <CONNECT>`: short options at 2 spaces, long-only at 6;
# descriptions (long help puts them on their own lines) are indented further.
_HELP_OPTION = re.compile(r"^(?:  -([A-Za-z0-9]), |      )--([A-Za-z0-9][A-Za-z0-9-]*)")
_HELP_COMMAND = re.compile(r"^  ([a-z][a-z0-9-]*)(\s|$)")


def parse_help_options(text: str) -> dict[str, bool]:
    """Flag name -> takes a value, from clap's help (both the short and the long layouts)."""
    options: dict[str, bool] = {}
    for line in text.splitlines():
        m = _HELP_OPTION.match(line)
        if m:
            rest = line[m.start(2) + len(m.group(2)):]
            options[m.group(2)] = bool(re.match(r"^(\.\.\.)?[ =]<", rest) or
                                       re.match(r"^ \[<", rest))
            if m.group(1):
                options["-" + m.group(1)] = False
    return options


def parse_help_commands(text: str) -> set[str]:
    commands, inside = set(), False
    for line in text.splitlines():
        if line.startswith("Commands:"):
            inside = True
            continue
        if inside:
            if not line.strip() or not line.startswith("  "):
                if line and not line.startswith(" "):
                    inside = False
                continue
            m = _HELP_COMMAND.match(line)
            if m:
                commands.add(m.group(1))
    return commands


def load_help(binary: str) -> CorralHelp:
    def run(*args):
        p = subprocess.run([binary, *args, "--help"], capture_output=True, text=True,
                           timeout=60, env={**os.environ, "NO_COLOR": "1", "COLUMNS": "200"})
        if p.returncode != 0:
            raise RuntimeError(f"`{binary} {' '.join(args)} --help` exited {p.returncode}: "
                               f"{p.stderr.strip()[:400]}")
        return p.stdout
    top = run()
    help_ = CorralHelp(binary, parse_help_options(top), {}, parse_help_commands(top))
    for role in sorted(ROLES & help_.subcommands):
        text = run(role)
        help_.roles[role] = parse_help_options(text)
        for sub in sorted(HEALTH_TARGETS & parse_help_commands(text)) if role == "health" \
                else []:
            help_.roles[f"health {sub}"] = parse_help_options(run(role, sub))
    return help_


def find_binary(explicit: str | None) -> str | None:
    if explicit:
        return explicit
    for profile in ("debug", "release"):
        path = REPO / "target" / profile / "corral"
        if path.is_file() and os.access(path, os.X_OK):
            return str(path)
    return None


# ----------------------------------------------------------------------------- rendering


@dataclass
class Rendering:
    name: str                     # "base", "overlays/tls", "all components"
    resources: list[dict]
    source: dict[tuple[str, str], str]   # (kind, name) -> file it comes from


def load_yaml_docs(path: Path) -> list[dict]:
    with open(path) as f:
        return [d for d in yaml.safe_load_all(f) if d]


def kustomizations(root: Path) -> list[Path]:
    return sorted(p.parent for p in root.rglob("kustomization.yaml")
                  if "certs" not in p.relative_to(root).parts)


def kustomization_refs(kdir: Path) -> tuple[set[Path], list[str]]:
    """Every path a kustomization names (files and directories), and its own errors."""
    k = load_yaml_docs(kdir / "kustomization.yaml")[0] or {}
    refs, errors = set(), []
    for key in ("resources", "components"):
        for r in k.get(key) or []:
            refs.add((kdir / r).resolve())
    for p in k.get("patches") or []:
        if isinstance(p, dict) and p.get("path"):
            refs.add((kdir / p["path"]).resolve())
    for key in ("patchesStrategicMerge",):
        for p in k.get(key) or []:
            if isinstance(p, str) and not p.lstrip().startswith(("apiVersion", "-")):
                refs.add((kdir / p).resolve())
    for key in ("configMapGenerator", "secretGenerator"):
        for g in k.get(key) or []:
            for f in g.get("files") or []:
                refs.add((kdir / f.split("=", 1)[-1]).resolve())
            for f in g.get("envs") or []:
                refs.add((kdir / f).resolve())
    return refs, errors


def generator_sources(root: Path) -> dict[tuple[str, str], str]:
    """(kind, name) of generated ConfigMaps/Secrets -> 'dir/kustomization.yaml'."""
    out = {}
    for kdir in kustomizations(root):
        k = load_yaml_docs(kdir / "kustomization.yaml")[0] or {}
        for key, kind in (("configMapGenerator", "ConfigMap"), ("secretGenerator", "Secret")):
            for g in k.get(key) or []:
                rel = (kdir / "kustomization.yaml").relative_to(root)
                out.setdefault((kind, g["name"]), str(rel))
    return out


def source_index(root: Path) -> dict[tuple[str, str], str]:
    index = {}
    for path in sorted(root.rglob("*.yaml")):
        rel = path.relative_to(root)
        if path.name == "kustomization.yaml" or "certs" in rel.parts:
            continue
        try:
            for doc in load_yaml_docs(path):
                if isinstance(doc, dict) and "kind" in doc:
                    key = (doc["kind"], (doc.get("metadata") or {}).get("name", "?"))
                    index.setdefault(key, str(rel))
        except yaml.YAMLError:
            pass
    index.update({k: v for k, v in generator_sources(root).items() if k not in index})
    return index


def prepare_tree(root: Path, workdir: Path, report: Report) -> Path:
    """A copy of deploy/k8s with placeholders for generator inputs that are absent (the TLS
    certificates, made by deploy/tls/gen-certs.sh), and an overlay with every component."""
    tree = workdir / "k8s"
    shutil.copytree(root, tree, ignore=shutil.ignore_patterns("__pycache__"))
    absent = []
    for kdir in kustomizations(tree):
        k = load_yaml_docs(kdir / "kustomization.yaml")[0] or {}
        for key in ("configMapGenerator", "secretGenerator"):
            for g in k.get(key) or []:
                for f in g.get("files") or []:
                    path = kdir / f.split("=", 1)[-1]
                    if not path.exists():
                        rel = path.relative_to(tree)
                        absent.append(str(rel))
                        path.parent.mkdir(parents=True, exist_ok=True)
                        path.write_text(f"placeholder for {rel}\n")
    if absent:
        dirs = sorted({posixpath.dirname(a) for a in absent})
        report.note(f"{len(absent)} generator input(s) absent in {', '.join(dirs)} (made by "
                    f"deploy/tls/gen-certs.sh, see README.md): rendered with placeholders")
    components = sorted((p.parent.name for p in (tree / "components").glob("*/kustomization.yaml")),
                        key=lambda c: (c == "tls", c))  # tls patches what the others add
    if components:
        all_dir = tree / "overlays" / ".all-components"
        all_dir.mkdir(parents=True)
        (all_dir / "kustomization.yaml").write_text(yaml.safe_dump({
            "apiVersion": "kustomize.config.k8s.io/v1beta1", "kind": "Kustomization",
            "resources": ["../../base"],
            "components": [f"../../components/{c}" for c in components]}))
    return tree


def kustomize(kubectl: str, target: Path) -> tuple[list[dict] | None, str]:
    p = subprocess.run([kubectl, "kustomize", str(target)], capture_output=True, text=True,
                       timeout=120)
    if p.returncode != 0:
        return None, p.stderr.strip()
    return [d for d in yaml.safe_load_all(p.stdout) if d], ""


def render_fallback(tree: Path, target: Path, report: Report) -> tuple[list[dict] | None, str]:
    """Without kubectl: resources, generators without name suffixes and `namespace`, enough
    for the base. Overlays (patches, components) need kubectl."""
    k = load_yaml_docs(target / "kustomization.yaml")[0] or {}
    if k.get("components") or k.get("patches") or k.get("kind") == "Component":
        return None, "needs kubectl (components or patches)"
    out: list[dict] = []
    for r in k.get("resources") or []:
        path = target / r
        if path.is_dir():
            sub, err = render_fallback(tree, path, report)
            if sub is None:
                return None, err
            out += sub
        else:
            out += load_yaml_docs(path)
    for key, kind in (("configMapGenerator", "ConfigMap"), ("secretGenerator", "Secret")):
        for g in k.get(key) or []:
            if not (g.get("options") or {}).get("disableNameSuffixHash"):
                return None, "needs kubectl (generator with a name suffix)"
            data = {}
            for f in g.get("files") or []:
                name, _, path = f.rpartition("=") if "=" in f else ("", "", f)
                data[name or Path(path).name] = (target / path).read_text()
            meta = {"name": g["name"], "labels": (g.get("options") or {}).get("labels") or {}}
            if kind == "Secret":
                out.append({"apiVersion": "v1", "kind": "Secret", "metadata": meta,
                            "type": "Opaque", "data": {
                                n: base64.b64encode(v.encode()).decode() for n, v in data.items()}})
            else:
                out.append({"apiVersion": "v1", "kind": "ConfigMap", "metadata": meta,
                            "data": data})
    if k.get("namespace"):
        for res in out:
            if res.get("kind") not in CLUSTER_SCOPED:
                res.setdefault("metadata", {})["namespace"] = k["namespace"]
    return out, ""


def renderings(root: Path, report: Report, problems: list[Problem]) -> list[Rendering]:
    kubectl = shutil.which("kubectl")
    if not kubectl:
        report.note("kubectl is not installed: the base is rendered by check.py itself "
                    "(resources, generators, namespace); overlays are skipped")
    index = source_index(root)
    out = []
    with tempfile.TemporaryDirectory(prefix="corral-k8s-") as tmp:
        tree = prepare_tree(root, Path(tmp), report)
        targets = [("base", tree)]
        for kdir in sorted((tree / "overlays").glob("*/kustomization.yaml")):
            name = "all components" if kdir.parent.name == ".all-components" \
                else f"overlays/{kdir.parent.name}"
            targets.append((name, kdir.parent))
        for name, target in targets:
            if kubectl:
                resources, err = kustomize(kubectl, target)
            else:
                resources, err = render_fallback(tree, target, report)
                if resources is None and err.startswith("needs kubectl"):
                    report.note(f"{name}: skipped ({err})")
                    continue
            if resources is None:
                rel = target.relative_to(tree)
                problems.append(Problem(name, f"{rel}/kustomization.yaml" if str(rel) != "."
                                        else "kustomization.yaml", "Kustomization",
                                        "kustomize", f"does not build: {err}"))
                continue
            out.append(Rendering(name, resources, index))
    return out


# ----------------------------------------------------------------------------- schema


def check_schema(r: Rendering, problems: list[Problem], version: str) -> None:
    import kubernetes_validate
    from kubernetes_validate.utils import SchemaNotFoundError, ValidationError
    for res in r.resources:
        where = r.source.get((res.get("kind"), (res.get("metadata") or {}).get("name")), "?")
        try:
            kubernetes_validate.validate(res, version, strict=True)
        except ValidationError as e:
            path = ".".join(str(p) for p in e.path) or "(top level)"
            problems.append(Problem(r.name, where, kind_name(res), "schema",
                                    f"{path}: {e.message} (Kubernetes {e.version}, strict)"))
        except SchemaNotFoundError as e:
            problems.append(Problem(r.name, where, kind_name(res), "schema", e.message))


# ----------------------------------------------------------------------------- cross-refs


class Set:
    """One rendering's resources, by kind and name."""

    def __init__(self, r: Rendering):
        self.r = r
        self.by: dict[tuple[str, str], dict] = {}
        self.dupes: list[dict] = []
        for res in r.resources:
            key = (res.get("kind"), (res.get("metadata") or {}).get("name"))
            if key in self.by:
                self.dupes.append(res)
            self.by[key] = res

    def of(self, kind: str) -> list[dict]:
        return [res for (k, _), res in self.by.items() if k == kind]

    def get(self, kind: str, name: str) -> dict | None:
        return self.by.get((kind, name))

    def workloads(self) -> list[dict]:
        return [res for res in self.r.resources if res.get("kind") in WORKLOAD_KINDS]

    def where(self, res: dict) -> str:
        return self.r.source.get((res.get("kind"), (res.get("metadata") or {}).get("name")),
                                 "?")

    def object_data(self, kind: str, name: str) -> dict[str, str] | None:
        """Decoded data of a ConfigMap or Secret, or None if it is not in the set."""
        res = self.get(kind, name)
        if res is None:
            return None
        data = dict(res.get("data") or {})
        if kind == "Secret":
            decoded = {}
            for k, v in data.items():
                try:
                    decoded[k] = base64.b64decode(v).decode("utf-8", "replace")
                except (ValueError, TypeError):
                    decoded[k] = ""
            data = decoded
            data.update(res.get("stringData") or {})
        return data


def vct_names(res: dict) -> set[str]:
    if res.get("kind") != "StatefulSet":
        return set()
    return {(t.get("metadata") or {}).get("name") for t in
            (res.get("spec") or {}).get("volumeClaimTemplates") or []}


def statefulset_claims(s: Set) -> dict[str, tuple[dict, str]]:
    """Claim names a StatefulSet makes (<template>-<set>-<ordinal>) -> (StatefulSet, template)."""
    claims = {}
    for sts in s.of("StatefulSet"):
        replicas = replicas_of(sts)
        for t in vct_names(sts):
            for i in range(max(replicas, 1)):
                claims[f"{t}-{sts['metadata']['name']}-{i}"] = (sts, t)
    return claims


@dataclass
class Mounted:
    """What a path inside a container is."""
    kind: str            # "configMap", "secret", "emptyDir", "claim", "other", "none"
    volume: dict | None
    mount: dict | None
    obj: str | None = None      # ConfigMap/Secret name
    key: str | None = None
    optional: bool = False


def resolve_path(res: dict, container: dict, path: str) -> Mounted:
    spec = pod_spec(res) or {}
    volumes = {v.get("name"): v for v in spec.get("volumes") or []}
    best = None
    for m in container.get("volumeMounts") or []:
        mp = m.get("mountPath", "").rstrip("/")
        if path == mp or path.startswith(mp + "/"):
            if best is None or len(mp) > len(best.get("mountPath", "").rstrip("/")):
                best = m
    if best is None:
        return Mounted("none", None, None)
    mp = best["mountPath"].rstrip("/")
    rel = path[len(mp) + 1:] if path != mp else ""
    if best.get("subPath"):
        rel = posixpath.join(best["subPath"], rel) if rel else best["subPath"]
    name = best.get("name")
    if name in vct_names(res):
        return Mounted("claim", None, best)
    vol = volumes.get(name)
    if vol is None:
        return Mounted("none", None, best)
    if "persistentVolumeClaim" in vol:
        return Mounted("claim", vol, best)
    if "emptyDir" in vol or "ephemeral" in vol:
        return Mounted("emptyDir", vol, best)

    def lookup(kind, src, name_key):
        items = src.get("items")
        if items:
            for it in items:
                if it.get("path") == rel:
                    return Mounted(kind, vol, best, src.get(name_key), it.get("key"),
                                   bool(src.get("optional")))
            return None
        if rel and "/" not in rel:
            return Mounted(kind, vol, best, src.get(name_key), rel, bool(src.get("optional")))
        return None

    if "configMap" in vol:
        return lookup("configMap", vol["configMap"], "name") or Mounted("other", vol, best)
    if "secret" in vol:
        return lookup("secret", vol["secret"], "secretName") or Mounted("other", vol, best)
    if "projected" in vol:
        for src in vol["projected"].get("sources") or []:
            for kind in ("configMap", "secret"):
                if kind in src:
                    found = lookup(kind, src[kind], "name")
                    if found:
                        return found
        return Mounted("other", vol, best)
    return Mounted("other", vol, best)


def read_in_pod(s: Set, res: dict, container: dict, path: str) -> tuple[str | None, str]:
    m = resolve_path(res, container, path)
    if m.kind not in ("configMap", "secret"):
        return None, f"{path} is not a file from a ConfigMap or Secret mounted in the container"
    kind = "ConfigMap" if m.kind == "configMap" else "Secret"
    data = s.object_data(kind, m.obj)
    if data is None:
        return None, f"{path} comes from {kind} {m.obj}, which is not in the set"
    if m.key not in data:
        return None, f"{path} is key {m.key} of {kind} {m.obj}, which has no such key"
    return data[m.key], ""


def container_env(container: dict) -> dict[str, dict]:
    return {e.get("name"): e for e in container.get("env") or []}


def check_set(r: Rendering, problems: list[Problem], help_: CorralHelp | None,
              standalone: bool = False, base: Set | None = None) -> None:
    s = Set(r)

    def bad(res, rule, message):
        problems.append(Problem(r.name, s.where(res), kind_name(res), rule, message))

    for res in s.dupes:
        bad(res, "unique", "defined twice in one rendering")

    # Namespace: everything namespaced lives in corral.
    if not standalone and s.get("Namespace", NAMESPACE) is None:
        problems.append(Problem(r.name, "kustomization.yaml", f"Namespace/{NAMESPACE}",
                                "namespace", "the Namespace is not in the set"))
    for res in r.resources:
        if res.get("kind") in CLUSTER_SCOPED:
            continue
        ns = (res.get("metadata") or {}).get("namespace")
        if ns != NAMESPACE:
            bad(res, "namespace", f"namespace is {ns!r}, not {NAMESPACE!r}")

    workloads = s.workloads()

    # Workloads: selectors and their pod templates.
    for res in workloads:
        if res.get("kind") in ("Deployment", "StatefulSet", "DaemonSet"):
            sel = (res.get("spec") or {}).get("selector")
            if not sel or not (sel.get("matchLabels") or sel.get("matchExpressions")):
                bad(res, "selector", "has no spec.selector")
            elif not labels_match(sel, pod_labels(res)):
                bad(res, "selector", f"spec.selector {sel} does not match the pod template's "
                                     f"labels {pod_labels(res)}")

    # Services, PDBs, NetworkPolicies select some workload, on declared ports.
    for svc in s.of("Service"):
        spec = svc.get("spec") or {}
        if spec.get("type") == "ExternalName":
            continue
        sel = spec.get("selector")
        matched = [w for w in workloads if map_selects(sel, pod_labels(w))]
        if not matched:
            bad(svc, "service-selector", f"selector {sel} selects no workload in the set")
            continue
        for port in spec.get("ports") or []:
            target = port.get("targetPort", port.get("port"))
            if not any(port_declared(w, target) for w in matched):
                bad(svc, "service-port", f"targetPort {target!r} is no containerPort of "
                                         f"{', '.join(kind_name(w) for w in matched)}")
    for pdb in s.of("PodDisruptionBudget"):
        sel = (pdb.get("spec") or {}).get("selector")
        if not any(labels_match(sel, pod_labels(w)) for w in workloads):
            bad(pdb, "pdb-selector", f"selector {sel} selects no workload in the set")
    for np in s.of("NetworkPolicy"):
        spec = np.get("spec") or {}
        sel = spec.get("podSelector") or {}
        if not sel:
            continue  # {} = every pod of the namespace
        matched = [w for w in workloads if labels_match(sel, pod_labels(w))]
        if not matched:
            bad(np, "policy-selector", f"podSelector {sel} selects no workload in the set")
            continue
        for rule in spec.get("ingress") or []:
            for port in rule.get("ports") or []:
                if "port" in port and not any(port_declared(w, port["port"]) for w in matched):
                    bad(np, "policy-port", f"ingress port {port['port']!r} is no containerPort "
                                           f"of {', '.join(kind_name(w) for w in matched)}")

    # StatefulSets and their governing Services.
    for sts in s.of("StatefulSet"):
        svc_name = (sts.get("spec") or {}).get("serviceName")
        svc = s.get("Service", svc_name) if svc_name else None
        if svc is None:
            bad(sts, "statefulset-service", f"serviceName {svc_name!r} is no Service in the set")
        elif (svc.get("spec") or {}).get("clusterIP") != "None":
            bad(sts, "statefulset-service", f"Service {svc_name} is not headless (clusterIP: None)")
        elif not map_selects((svc.get("spec") or {}).get("selector"), pod_labels(sts)):
            bad(sts, "statefulset-service", f"Service {svc_name} does not select its pods")

    # HPAs target something that exists and can be measured.
    for hpa in s.of("HorizontalPodAutoscaler"):
        ref = (hpa.get("spec") or {}).get("scaleTargetRef") or {}
        target = s.get(ref.get("kind"), ref.get("name"))
        if target is None:
            bad(hpa, "hpa-target", f"scaleTargetRef {ref.get('kind')}/{ref.get('name')} is not "
                                   f"in the set")
            continue
        if ref.get("apiVersion") != target.get("apiVersion"):
            bad(hpa, "hpa-target", f"scaleTargetRef apiVersion {ref.get('apiVersion')} is not "
                                   f"{target.get('apiVersion')}")
        for metric in (hpa.get("spec") or {}).get("metrics") or []:
            res_metric = metric.get("resource") or {}
            if metric.get("type") == "Resource" and \
                    (res_metric.get("target") or {}).get("type") == "Utilization":
                for c in (pod_spec(target) or {}).get("containers") or []:
                    if res_metric.get("name") not in ((c.get("resources") or {}).get("requests")
                                                      or {}):
                        bad(hpa, "hpa-target", f"{res_metric.get('name')} utilization needs a "
                                               f"{res_metric.get('name')} request on container "
                                               f"{c.get('name')} of {kind_name(target)}")

    claims = statefulset_claims(base or s)
    for res in workloads:
        check_pod(s, res, bad, help_, claims, standalone)

    if not standalone:
        check_roles(s, bad)
        check_unused(s, bad)


def check_unused(s: Set, bad) -> None:
    """ConfigMaps and Secrets nobody uses are usually a renamed reference."""
    used = set()
    for res in s.workloads():
        spec = pod_spec(res) or {}
        for v in spec.get("volumes") or []:
            if "configMap" in v:
                used.add(("ConfigMap", v["configMap"].get("name")))
            if "secret" in v:
                used.add(("Secret", v["secret"].get("secretName")))
            for src in (v.get("projected") or {}).get("sources") or []:
                if "configMap" in src:
                    used.add(("ConfigMap", src["configMap"].get("name")))
                if "secret" in src:
                    used.add(("Secret", src["secret"].get("name")))
        for c in (spec.get("containers") or []) + (spec.get("initContainers") or []):
            for e in c.get("envFrom") or []:
                if "configMapRef" in e:
                    used.add(("ConfigMap", e["configMapRef"].get("name")))
                if "secretRef" in e:
                    used.add(("Secret", e["secretRef"].get("name")))
            for e in c.get("env") or []:
                vf = e.get("valueFrom") or {}
                if "configMapKeyRef" in vf:
                    used.add(("ConfigMap", vf["configMapKeyRef"].get("name")))
                if "secretKeyRef" in vf:
                    used.add(("Secret", vf["secretKeyRef"].get("name")))
    for kind in ("ConfigMap", "Secret"):
        for res in s.of(kind):
            if (kind, res["metadata"]["name"]) not in used:
                bad(res, "unused", "no pod mounts or reads it")


def check_pod(s: Set, res: dict, bad, help_: CorralHelp | None,
              claims: dict[str, tuple[dict, str]], standalone: bool) -> None:
    spec = pod_spec(res) or {}
    psc = spec.get("securityContext") or {}
    volumes = {v.get("name"): v for v in spec.get("volumes") or []}
    vcts = vct_names(res)
    mounted = set()

    if spec.get("automountServiceAccountToken") is not False:
        bad(res, "security", "automountServiceAccountToken is not false (corral needs no "
                             "Kubernetes API access)")

    # Volumes and what they reference.
    for name, v in volumes.items():
        refs = []
        if "configMap" in v:
            refs.append(("ConfigMap", v["configMap"].get("name"), v["configMap"]))
        if "secret" in v:
            refs.append(("Secret", v["secret"].get("secretName"), v["secret"]))
        for src in (v.get("projected") or {}).get("sources") or []:
            if "configMap" in src:
                refs.append(("ConfigMap", src["configMap"].get("name"), src["configMap"]))
            if "secret" in src:
                refs.append(("Secret", src["secret"].get("name"), src["secret"]))
        for kind, obj, src in refs:
            data = s.object_data(kind, obj)
            if data is None:
                bad(res, "volume-ref", f"volume {name} uses {kind} {obj}, which is not in the set")
                continue
            for it in src.get("items") or []:
                key = it.get("key")
                # An empty, optional object is a placeholder (the TLS Secret); one with data
                # must have every key a pod asks for.
                if key not in data and (data or not src.get("optional")):
                    bad(res, "volume-ref", f"volume {name} wants key {key} of {kind} {obj}, "
                                           f"which has {sorted(data) or 'no keys'}")
        if "persistentVolumeClaim" in v:
            claim = v["persistentVolumeClaim"].get("claimName")
            if s.get("PersistentVolumeClaim", claim) is None and claim not in claims:
                bad(res, "volume-ref", f"volume {name} uses claim {claim}, which neither the set "
                                       f"nor a StatefulSet's volumeClaimTemplates make")
            elif claim in claims:
                owner, template = claims[claim]
                if owner is not res and not (
                        v["persistentVolumeClaim"].get("readOnly") and all(
                            m.get("readOnly") for c in spec.get("containers") or []
                            for m in c.get("volumeMounts") or [] if m.get("name") == name)):
                    bad(res, "dataset-owner", f"mounts {claim} ({kind_name(owner)}'s "
                                              f"{template}) writable: only its StatefulSet may")
                if template == "dataset" and not standalone:
                    bad(res, "dataset-owner", f"mounts the dataset claim {claim}: only the "
                                              f"archiver does (tools/dataset-reader.yaml "
                                              f"mounts it read-only, applied by hand)")

    containers = spec.get("containers") or []
    for c in containers + (spec.get("initContainers") or []):
        cname = f"container {c.get('name')}"
        env = container_env(c)
        for m in c.get("volumeMounts") or []:
            mounted.add(m.get("name"))
            if m.get("name") not in volumes and m.get("name") not in vcts:
                bad(res, "volume-ref", f"{cname} mounts {m.get('name')}, which is no volume or "
                                       f"volumeClaimTemplate")
        for e in c.get("envFrom") or []:
            for key, kind in (("configMapRef", "ConfigMap"), ("secretRef", "Secret")):
                if key in e and s.get(kind, e[key].get("name")) is None \
                        and not e[key].get("optional"):
                    bad(res, "env-ref", f"{cname} envFrom {kind} {e[key].get('name')}, which "
                                        f"is not in the set")
        for e in c.get("env") or []:
            vf = e.get("valueFrom") or {}
            for key, kind in (("configMapKeyRef", "ConfigMap"), ("secretKeyRef", "Secret")):
                if key in vf:
                    data = s.object_data(kind, vf[key].get("name"))
                    if (data is None or vf[key].get("key") not in data) \
                            and not vf[key].get("optional"):
                        bad(res, "env-ref", f"{cname} env {e.get('name')} wants key "
                                            f"{vf[key].get('key')} of {kind} "
                                            f"{vf[key].get('name')}, which is not in the set")
        # $(VAR) in command/args must be defined, or Kubernetes passes it literally.
        for arg in (c.get("command") or []) + (c.get("args") or []):
            for var in re.findall(r"(?<!\$)\$\(([A-Za-z_][A-Za-z0-9_]*)\)", str(arg)):
                if var not in env:
                    bad(res, "env-var", f"{cname} uses $({var}) in its arguments, but defines "
                                        f"no env {var}: Kubernetes would pass it literally")
        check_container(s, res, c, bad, help_, psc, standalone)
    for name in volumes:
        if name not in mounted:
            bad(res, "volume-ref", f"volume {name} is mounted by no container")
    for t in vcts:
        if t not in mounted:
            bad(res, "volume-ref", f"volumeClaimTemplate {t} is mounted by no container")


def check_container(s: Set, res: dict, c: dict, bad, help_: CorralHelp | None,
                    psc: dict, standalone: bool) -> None:
    cname = f"container {c.get('name')}"
    csc = c.get("securityContext") or {}
    image = str(c.get("image", ""))
    name, tag = image_parts(image)
    is_corral = name == IMAGE_NAME

    # Image.
    if not is_corral and not standalone:
        bad(res, "image", f"{cname} runs {image!r}, not the corral image ({IMAGE_NAME}:latest "
                          f"or <registry>/{IMAGE_NAME}:<tag>)")
    if tag == "latest" and c.get("imagePullPolicy", "Always") == "Always":
        bad(res, "image", f"{cname}: {image} with imagePullPolicy Always (the default for "
                          f":latest) pulls from a registry; the image is built and loaded "
                          f"locally: IfNotPresent")

    # Security.
    non_root = csc.get("runAsNonRoot", psc.get("runAsNonRoot"))
    uid = csc.get("runAsUser", psc.get("runAsUser"))
    if non_root is not True:
        bad(res, "security", f"{cname}: runAsNonRoot is not true")
    if uid == 0:
        bad(res, "security", f"{cname}: runAsUser is 0")
    if csc.get("allowPrivilegeEscalation") is not False:
        bad(res, "security", f"{cname}: allowPrivilegeEscalation is not false")
    if csc.get("readOnlyRootFilesystem") is not True:
        bad(res, "security", f"{cname}: readOnlyRootFilesystem is not true")
    if csc.get("privileged"):
        bad(res, "security", f"{cname}: privileged")
    if "ALL" not in ((csc.get("capabilities") or {}).get("drop") or []):
        bad(res, "security", f"{cname}: capabilities.drop does not contain ALL")
    if ((csc.get("capabilities") or {}).get("add")):
        bad(res, "security", f"{cname}: adds capabilities")
    seccomp = (csc.get("seccompProfile") or psc.get("seccompProfile") or {}).get("type")
    if seccomp not in ("RuntimeDefault", "Localhost"):
        bad(res, "security", f"{cname}: no seccompProfile RuntimeDefault")

    # Resources.
    resources = c.get("resources") or {}
    for part in ("requests", "limits"):
        for what in ("cpu", "memory"):
            if what not in (resources.get(part) or {}):
                bad(res, "resources", f"{cname}: no {what} {part[:-1]}")

    # Probes.
    for probe_name in ("startupProbe", "readinessProbe", "livenessProbe"):
        probe = c.get(probe_name)
        if not probe:
            continue
        if "exec" in probe:
            cmd = [str(x) for x in probe["exec"].get("command") or []]
            if not cmd or cmd[0] != CORRAL_BIN:
                bad(res, "probe-exec", f"{cname} {probe_name} runs {cmd[:1]}: the image has no "
                                       f"shell; exec probes run {CORRAL_BIN} itself")
            else:
                check_invocation(s, res, c, cmd[1:], bad, help_, f"{cname} {probe_name}")
            timeout = probe.get("timeoutSeconds", 1)
            m = re.search(r"--timeout-s(?:=|\s)(\d+)", " ".join(cmd))
            if m and int(m.group(1)) >= timeout:
                bad(res, "probe-exec", f"{cname} {probe_name}: timeoutSeconds {timeout} is not "
                                       f"above the command's --timeout-s {m.group(1)}")
        for kind in ("tcpSocket", "httpGet", "grpc"):
            if kind in probe:
                port = probe[kind].get("port")
                if not port_declared(res, port):
                    bad(res, "probe-port", f"{cname} {probe_name} {kind} port {port!r} is no "
                                           f"containerPort")

    # The corral invocation.
    if is_corral:
        if c.get("command"):
            bad(res, "args", f"{cname} overrides the image's entrypoint (command:); give "
                             f"corral's arguments as args:")
        check_invocation(s, res, c, [str(a) for a in c.get("args") or []], bad, help_, cname,
                         main=True)


def router_endpoint(s: Set) -> tuple[str | None, int | None]:
    """The router's scheme (from its --listen) and the Service port."""
    svc = s.get("Service", ROUTER_SERVICE)
    port = None
    if svc:
        ports = (svc.get("spec") or {}).get("ports") or []
        port = ports[0].get("port") if ports else None
    scheme = None
    for w in s.workloads():
        for c in (pod_spec(w) or {}).get("containers") or []:
            a = parse_corral_args([str(x) for x in c.get("args") or []])
            if a.role == "router":
                for listen in a.values("listen") or ["tcp/0.0.0.0:7447"]:
                    scheme = listen.split("/", 1)[0]
    return scheme, port


def check_endpoint(s: Set, endpoint: str) -> str | None:
    """Why `endpoint` is not the router Service, or None."""
    scheme, port = router_endpoint(s)
    m = re.match(r"^([a-z0-9]+)/([^:/]+):(\d+)$", endpoint)
    if not m:
        return f"{endpoint!r} is not <scheme>/<host>:<port>"
    if m.group(2) not in ROUTER_HOSTS:
        return (f"{endpoint!r} is not the router Service (tcp/{ROUTER_SERVICE}."
                f"{NAMESPACE}.svc.cluster.local:{port or 7447})")
    if port is not None and int(m.group(3)) != int(port):
        return f"{endpoint!r}: the router Service listens on port {port}"
    if scheme and m.group(1) != scheme:
        return f"{endpoint!r}: the router listens on {scheme}/"
    return None


def check_invocation(s: Set, res: dict, c: dict, argv: list[str], bad,
                     help_: CorralHelp | None, what: str, main: bool = False) -> None:
    env = container_env(c)

    def takes(key, flag):
        options = help_.roles.get(key, help_.globals_) if key else help_.globals_
        return options.get(flag, flag in VALUE_FLAGS)
    a = parse_corral_args(argv, takes if help_ else None)
    for e in a.errors:
        bad(res, "flags", f"{what}: {e}")
    if a.role is None:
        bad(res, "args", f"{what}: no corral subcommand in {argv}")
        return
    if a.role not in ROLES:
        bad(res, "args", f"{what}: `corral {a.role}` is not a role this deployment runs "
                         f"({', '.join(sorted(ROLES))})")
        return
    if a.role == "health" and a.sub not in HEALTH_TARGETS:
        bad(res, "args", f"{what}: `corral health {a.sub}`: the targets are "
                         f"{', '.join(sorted(HEALTH_TARGETS))}")
        return
    positionals = a.positionals
    if a.role == "health" and a.sub == "http":
        positionals = positionals[1:]  # HOST:PORT

    # Flags the binary accepts.
    if help_:
        if a.key() not in help_.roles:
            bad(res, "flags", f"{what}: `{help_.binary} --help` lists no `{a.title()}`")
        else:
            accepted = help_.roles[a.key()]
            for flag, _ in a.globals_:
                if flag not in help_.globals_ and not re.fullmatch(r"-v+", flag):
                    bad(res, "flags", f"{what}: `corral --{flag}` is not a global flag "
                                      f"(corral --help)")
            for flag, _ in a.flags:
                if re.fullmatch(r"-v+", flag):
                    continue
                if flag not in accepted:
                    bad(res, "flags", f"{what}: `{a.title()}` has no flag --{flag} "
                                      f"({a.title()} --help)")
        if positionals:
            bad(res, "flags", f"{what}: unexpected arguments {positionals} after "
                              f"`{a.title()}`")

    # The bus.
    scheme, _ = router_endpoint(s)
    runs_router = any(parse_corral_args([str(x) for x in k.get("args") or []]).role == "router"
                      for k in (pod_spec(res) or {}).get("containers") or [])
    if a.has("multicast-scouting"):
        bad(res, "no-multicast", f"{what}: --multicast-scouting: discovery must stay explicit")
    for mode in a.values("mode"):
        want = "router" if a.role == "router" else "client"
        if mode != want:
            bad(res, "client-mode", f"{what}: --mode {mode}: `{a.title()}` runs as {want}")
    bus_client = a.role in CLIENT_ROLES and not (a.role == "health" and a.sub == "http")
    if bus_client:
        connects = a.values("connect")
        if not connects:
            bad(res, "connect", f"{what}: no --connect: every client connects to the router "
                                f"Service explicitly")
        for endpoint in connects:
            # The router's own probe checks this pod: loopback, on the router's port.
            m = re.match(r"^([a-z0-9]+)/(127\.0\.0\.1|localhost):(\d+)$", endpoint)
            if a.key() == "health router" and runs_router and m:
                listens = [e for k in (pod_spec(res) or {}).get("containers") or []
                           for e in (parse_corral_args([str(x) for x in k.get("args") or []])
                                     .values("listen"))]
                if not any(e.split("/", 1)[0] == m.group(1) and e.endswith(":" + m.group(3))
                           for e in listens or ["tcp/0.0.0.0:7447"]):
                    bad(res, "connect", f"{what}: --connect {endpoint}: the router here listens "
                                        f"on {listens}")
                continue
            why = check_endpoint(s, endpoint)
            if why:
                bad(res, "connect", f"{what}: --connect {why}")
        if a.role != "gateway" and a.values("listen"):
            bad(res, "connect", f"{what}: --listen on a client: clients listen on nothing")
    if a.role == "router":
        for endpoint in a.values("listen") or ["tcp/0.0.0.0:7447"]:
            m = re.match(r"^([a-z0-9]+)/([^:]+):(\d+)$", endpoint)
            if not m or not any(str(p.get("containerPort")) == m.group(3)
                                for p in c.get("ports") or []):
                bad(res, "router-port", f"{what}: --listen {endpoint} is on no containerPort")
        if a.values("connect"):
            bad(res, "connect", f"{what}: the router connects to {a.values('connect')}: one "
                                f"router, every client connects to it")
    if a.role == "gateway":
        for listen in a.values("listen"):
            port = listen.rsplit(":", 1)[-1]
            if not any(str(p.get("containerPort")) == port for p in c.get("ports") or []):
                bad(res, "gateway-port", f"{what}: --listen {listen} is on no containerPort")

    # Files the invocation reads.
    config_path = (a.values("config") or [None])[0]
    if config_path is None and "CORRAL_CONFIG" in env:
        config_path = env["CORRAL_CONFIG"].get("value")
    config = None
    if config_path:
        text, why = read_in_pod(s, res, c, config_path)
        if text is None:
            bad(res, "config-file", f"{what}: --config {why}")
        else:
            try:
                config = tomllib.loads(text)
            except tomllib.TOMLDecodeError as e:
                bad(res, "config-file", f"{what}: {config_path} is not TOML: {e}")
            if config is not None:
                check_bus_section(s, res, config, config_path, bad, what)
    for zc in a.values("zenoh-config"):
        text, why = read_in_pod(s, res, c, zc)
        if text is None:
            bad(res, "zenoh-config", f"{what}: --zenoh-config {why}")
        else:
            for path in re.findall(r'"(/[^"]+)"', text):
                m = resolve_path(res, c, path)
                if m.kind == "none" or (m.kind in ("configMap", "secret") and
                                        read_in_pod(s, res, c, path)[0] is None):
                    bad(res, "zenoh-config", f"{what}: {zc} names {path}, which the container "
                                             f"does not mount")

    # TLS: the certificates --tls-dir reads, for the identity it uses.
    tls_dirs = a.values("tls-dir") + ([(config or {}).get("bus", {}).get("tls", {}).get("dir")]
                                      if (config or {}).get("bus", {}).get("tls") else [])
    if bus_client or a.role == "router":
        uses_tls = scheme == "tls" or any(e.startswith("tls/") for e in
                                          a.values("connect") + a.values("listen"))
        if uses_tls and not tls_dirs and not a.values("zenoh-config"):
            bad(res, "tls-files", f"{what}: tls/ without --tls-dir (or --zenoh-config): no "
                                  f"certificate to show")
        if tls_dirs and not uses_tls:
            bad(res, "tls-files", f"{what}: --tls-dir with plain tcp/ endpoints")
    for tls_dir in tls_dirs:
        identity = (a.values("identity") or [None])[0] or default_identity(a)
        if not identity:
            bad(res, "tls-files", f"{what}: --tls-dir without --identity: `{a.title()}` has no "
                                  f"identity of its own")
            continue
        for name in ("ca.pem", f"{identity}.pem", f"{identity}-key.pem"):
            path = posixpath.join(tls_dir, name)
            text, why = read_in_pod(s, res, c, path)
            if not text:
                bad(res, "tls-files", f"{what}: identity {identity} needs {path}: "
                                      f"{why or 'it is empty'}")
            elif name == f"{identity}.pem" and "BEGIN CERTIFICATE" in text:
                info = cert_info(text)
                if info is not None and info["cn"] != identity:
                    bad(res, "tls-files", f"{what}: {path} is the certificate of "
                                          f"{info['cn']!r}, not of identity {identity!r}")
        # The router's certificate must name the host every client dials.
        if bus_client:
            cert, _ = router_certificate(s)
            for endpoint in a.values("connect"):
                m = re.match(r"^tls/([^:/]+):\d+$", endpoint)
                if cert and m and m.group(1) not in cert["dns"] | cert["ip"]:
                    bad(res, "tls-files", f"{what}: the router's certificate names "
                                          f"{sorted(cert['dns'] | cert['ip'])}, not "
                                          f"{m.group(1)} (gen-certs.sh --router-name)")

    # `corral health worker` without --id looks for the host name, which is the pod name: the
    # worker must take its id from the pod name too.
    if a.key() == "health worker" and not a.values("id"):
        worker = parse_corral_args([str(x) for x in c.get("args") or []])
        ids = worker.values("id")
        m = re.fullmatch(r"\$\(([A-Za-z_][A-Za-z0-9_]*)\)", ids[0]) if ids else None
        field_path = (((env.get(m.group(1)) or {}).get("valueFrom") or {}).get("fieldRef") or {}
                      ).get("fieldPath") if m else None
        if field_path != "metadata.name":
            bad(res, "probe-id", f"{what}: no --id, so it looks for the host name (the pod "
                                 f"name), but the worker's id is {ids[0] if ids else 'unset'}")

    # Plain links beyond loopback need --insecure; with every link tls/ it stays off.
    if bus_client or a.role == "router":
        endpoints = a.values("connect") + (a.values("listen") if a.role == "router" else [])
        if not a.values("connect") and config is not None:
            endpoints += (config.get("bus") or {}).get("connect") or []
        plain = [e for e in endpoints if in_the_clear_beyond_loopback(e)]
        flag_on = a.has("insecure")
        env_on = str((env.get("CORRAL_INSECURE") or {}).get("value", "")).lower() in TRUTHY
        file_on = ((config or {}).get("bus") or {}).get("insecure") is True
        if plain and not (flag_on or env_on or file_on):
            bad(res, "insecure", f"{what}: {', '.join(plain)} is plain and not loopback: corral "
                                 f"refuses it without --insecure (or CORRAL_INSECURE=true)")
        if not plain and endpoints and all(e.startswith("tls/") for e in endpoints) and \
                (flag_on or env_on or file_on):
            bad(res, "insecure", f"{what}: --insecure (or CORRAL_INSECURE) is on although every "
                                 f"link is tls/: a plain link would pass unnoticed")

    # Under TLS a worker presents `worker-<id>`: its own certificate needs a fixed id.
    if a.role == "worker" and tls_dirs:
        ids = a.values("id")
        identity = (a.values("identity") or [None])[0] or default_identity(a)
        replicated = res.get("kind") in ("Deployment", "StatefulSet") and (
            replicas_of(res) > 1 or any(
                (h.get("spec") or {}).get("scaleTargetRef", {}).get("name") ==
                res["metadata"]["name"] for h in s.of("HorizontalPodAutoscaler")))
        if not ids or "$(" in ids[0] or replicated:
            why = ("its pods are replicas of one template" if replicated else
                   f"its id is {ids[0]!r}" if ids else "it has no --id")
            bad(res, "worker-identity", f"{what}: under TLS each worker presents a certificate "
                                        f"of its own (worker-<id>), so it needs a fixed --id "
                                        f"and one pod: {why}")
        elif identity != WORKER_PREFIX + ids[0]:
            bad(res, "worker-identity", f"{what}: worker {ids[0]} presents {identity!r}: the "
                                        f"router admits it only as {WORKER_PREFIX + ids[0]!r}")

    # Access control: the router admits the operators of the coordinator's registry and the
    # workers that run.
    if a.role == "router" and (a.has("access-control") or a.values("acl-operator")
                               or a.values("acl-worker")):
        if not tls_dirs or scheme != "tls":
            bad(res, "acl", f"{what}: --access-control needs --tls-dir and tls/ endpoints")
        ids = sorted({o.get("id") for o in ((config or {}).get("coordinator") or {})
                      .get("operators") or []} | set(a.values("acl-operator")))
        theirs = coordinator_operator_ids(s)
        if not ids:
            bad(res, "acl", f"{what}: --access-control admits no operator (no registry in "
                            f"--config, no --acl-operator)")
        elif theirs is not None and set(ids) != set(theirs):
            bad(res, "acl", f"{what}: the router admits {ids}, the coordinator's registry holds "
                            f"{sorted(theirs)}")
        admitted = sorted({w for v in a.values("acl-worker") for w in v.split(",") if w})
        running = sorted(running_worker_ids(s))
        if not admitted:
            bad(res, "acl", f"{what}: --access-control admits no worker (no --acl-worker)")
        elif admitted != running:
            bad(res, "acl", f"{what}: the router admits workers {admitted}, the workers that "
                            f"run are {running}")
    if main:
        check_role_paths(s, res, c, a, config, config_path, bad, what)


def default_identity(a: CorralArgs) -> str | None:
    """The identity an invocation presents without --identity (None: it must name one)."""
    if a.role == "worker":
        ids = a.values("id")
        return WORKER_PREFIX + ids[0] if ids else None
    return DEFAULT_IDENTITY.get(a.role)


def in_the_clear_beyond_loopback(endpoint: str) -> bool:
    """As corral_bus decides: a Zenoh endpoint other than tls/ and unixsock-stream/ on an
    address that is not loopback (127.0.0.0/8, ::1, localhost)."""
    import ipaddress
    scheme, sep, rest = endpoint.partition("/")
    if not sep or scheme in ("tls", "unixsock-stream"):
        return False
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    host = address[1:].split("]", 1)[0] if address.startswith("[") else address.rsplit(":", 1)[0]
    if host.lower() == "localhost":
        return False
    try:
        return not ipaddress.ip_address(host).is_loopback
    except ValueError:
        return True


def running_worker_ids(s: Set) -> set[str]:
    """The fixed ids (--id) of the worker workloads in the set."""
    ids = set()
    for w in s.workloads():
        for c in (pod_spec(w) or {}).get("containers") or []:
            a = parse_corral_args([str(x) for x in c.get("args") or []])
            if a.role == "worker":
                ids.update(a.values("id")[:1])
    return ids


def cert_info(pem: str) -> dict | None:
    """Common name and subject alternative names of a PEM certificate (None if unreadable)."""
    import ssl
    with tempfile.NamedTemporaryFile("w", suffix=".pem", delete=False) as f:
        f.write(pem)
    try:
        decoded = ssl._ssl._test_decode_cert(f.name)  # the stdlib's own X.509 reader
    except (ssl.SSLError, OSError, AttributeError):
        return None
    finally:
        os.unlink(f.name)
    cn = next((v for rdn in decoded.get("subject", ()) for k, v in rdn if k == "commonName"),
              None)
    san = decoded.get("subjectAltName", ())
    return {"cn": cn, "dns": {v for k, v in san if k == "DNS"},
            "ip": {v for k, v in san if k == "IP Address"}}


def router_certificate(s: Set) -> tuple[dict | None, str]:
    for w in s.workloads():
        for c in (pod_spec(w) or {}).get("containers") or []:
            a = parse_corral_args([str(x) for x in c.get("args") or []])
            if a.role == "router" and a.values("tls-dir"):
                identity = (a.values("identity") or ["router"])[0]
                path = posixpath.join(a.values("tls-dir")[0], f"{identity}.pem")
                text, _ = read_in_pod(s, w, c, path)
                if text and "BEGIN CERTIFICATE" in text:
                    return cert_info(text), path
    return None, ""


def coordinator_operator_ids(s: Set) -> list[str] | None:
    for w in s.workloads():
        for c in (pod_spec(w) or {}).get("containers") or []:
            a = parse_corral_args([str(x) for x in c.get("args") or []])
            if a.role == "coordinator" and a.values("config"):
                text, _ = read_in_pod(s, w, c, a.values("config")[0])
                if text:
                    try:
                        section = tomllib.loads(text).get("coordinator") or {}
                    except tomllib.TOMLDecodeError:
                        return None
                    return [o.get("id") for o in section.get("operators") or []]
    return None


def check_bus_section(s: Set, res: dict, config: dict, path: str, bad, what: str) -> None:
    bus = config.get("bus")
    if bus is None:
        return
    if bus.get("mode") != "client":
        bad(res, "config-bus", f"{what}: {path} [bus] mode is {bus.get('mode')!r}: must be "
                               f"\"client\" (a [bus] without mode is peer mode)")
    if bus.get("multicast_scouting", False) is not False:
        bad(res, "no-multicast", f"{what}: {path} [bus] multicast_scouting is on")
    if bus.get("listen"):
        bad(res, "config-bus", f"{what}: {path} [bus] listen {bus['listen']}: clients listen "
                               f"on nothing")
    for endpoint in bus.get("connect") or []:
        # The flags' scheme wins over the file's (the tls component switches the flags only).
        why = check_endpoint(s, re.sub(r"^[a-z0-9]+/", (router_endpoint(s)[0] or "tcp") + "/",
                                       endpoint))
        if why:
            bad(res, "config-bus", f"{what}: {path} [bus] connect {why}")


def check_role_paths(s: Set, res: dict, c: dict, a: CorralArgs, config: dict | None,
                     config_path: str | None, bad, what: str) -> None:
    """Where each role writes: the root filesystem is read-only, and state must last."""
    config = config or {}
    base_dir = posixpath.dirname(config_path) if config_path else "/"

    def resolve(p: str) -> str:
        return p if p.startswith("/") else posixpath.normpath(posixpath.join(base_dir, p))

    def durable(path: str, label: str, claim_required: bool, size_needed: float | None = None):
        m = resolve_path(res, c, path)
        if m.kind == "none" or m.kind in ("configMap", "secret", "other") or \
                (m.mount or {}).get("readOnly"):
            bad(res, "durable-path", f"{what}: {label} {path} is on no writable volume (the root "
                                     f"filesystem is read-only)")
            return
        if claim_required and m.kind != "claim":
            bad(res, "durable-path", f"{what}: {label} {path} is on a {m.kind}: it must outlive "
                                     f"the pod (a PersistentVolumeClaim)")
        if size_needed:
            size = None
            if m.kind == "emptyDir":
                size = (m.volume.get("emptyDir") or {}).get("sizeLimit")
            elif m.kind == "claim" and m.volume is None:
                for t in (res.get("spec") or {}).get("volumeClaimTemplates") or []:
                    if t["metadata"]["name"] == m.mount.get("name"):
                        size = (((t.get("spec") or {}).get("resources") or {})
                                .get("requests") or {}).get("storage")
            if size is None:
                bad(res, "durable-path", f"{what}: {label} {path}: the volume has no size; the "
                                         f"spool may grow to {int(size_needed)} bytes")
            elif (quantity_bytes(size) or 0) < size_needed:
                bad(res, "durable-path", f"{what}: {label} {path}: volume size {size} is below "
                                         f"spool_max_bytes ({int(size_needed)}): the kubelet "
                                         f"would evict the pod before backpressure starts")

    role = a.role
    if role == "coordinator":
        section = config.get("coordinator") or {}
        if section.get("plan_file"):
            plan = resolve(section["plan_file"])
            text, why = read_in_pod(s, res, c, plan)
            if text is None:
                bad(res, "config-file", f"{what}: plan_file {why}")
            else:
                try:
                    tomllib.loads(text)
                except tomllib.TOMLDecodeError as e:
                    bad(res, "config-file", f"{what}: {plan} is not TOML: {e}")
        elif not (section.get("plan") or {}).get("tasks"):
            bad(res, "config-file", f"{what}: the coordinator's config has no plan_file and no "
                                    f"inline plan")
        if not section.get("state_path"):
            bad(res, "durable-path", f"{what}: no [coordinator] state_path: its state would live "
                                     f"in memory only")
        else:
            durable(posixpath.dirname(resolve(section["state_path"])), "state_path's directory",
                    True)
        if not section.get("operators"):
            bad(res, "config-file", f"{what}: no [[coordinator.operators]]: nobody can log in")
    if role == "archiver":
        out = (a.values("out") or [None])[0] or (config.get("archiver") or {}).get("out") \
            or "data"
        if not out.startswith("/") and not (a.values("out")):
            out = resolve(out)
        durable(out if out.startswith("/") else "/" + out, "the dataset (--out)", True)
    if role == "worker":
        section = config.get("worker") or {}
        spool = resolve(section.get("spool_dir") or "worker-spool")
        durable(spool, "the spool (spool_dir)", False,
                float(section.get("spool_max_bytes", 8 * 2**30)))
        ids = a.values("id")
        replicated = res.get("kind") in ("Deployment", "StatefulSet") and (
            replicas_of(res) > 1 or any(
                (h.get("spec") or {}).get("scaleTargetRef", {}).get("name") ==
                res["metadata"]["name"] for h in s.of("HorizontalPodAutoscaler")))
        if not ids and not section.get("id"):
            bad(res, "worker-id", f"{what}: no --id: the id would be the host name")
        for worker_id in ids:
            env = container_env(c)
            m = re.fullmatch(r"\$\(([A-Za-z_][A-Za-z0-9_]*)\)", worker_id)
            field_path = ((env.get(m.group(1)) or {}).get("valueFrom") or {}).get(
                "fieldRef", {}).get("fieldPath") if m else None
            if replicated and field_path != "metadata.name":
                bad(res, "worker-id", f"{what}: --id {worker_id}: replicas would share one id; "
                                      f"take it from the pod name (downward API metadata.name)")


def check_roles(s: Set, bad) -> None:
    """One router, one coordinator, one archiver; each role present."""
    seen: dict[str, list[dict]] = {}
    for w in s.workloads():
        for c in (pod_spec(w) or {}).get("containers") or []:
            a = parse_corral_args([str(x) for x in c.get("args") or []])
            if a.role:
                seen.setdefault(a.role, []).append(w)
    for role in ("router", "coordinator", "archiver", "worker"):
        if role not in seen:
            problems_obj = {"kind": "Set", "metadata": {"name": role}}
            bad(problems_obj, "roles", f"no workload runs `corral {role}`")
    for role in ("router", "coordinator", "archiver"):
        for w in seen.get(role, []):
            replicas = (w.get("spec") or {}).get("replicas", 1)
            if replicas != 1 and isinstance(replicas, int):
                bad(w, "single", f"runs `corral {role}` with {replicas} replicas: exactly one "
                                 f"(two {role}s would split the system)")
            for h in s.of("HorizontalPodAutoscaler"):
                if (h.get("spec") or {}).get("scaleTargetRef", {}).get("name") == \
                        w["metadata"]["name"]:
                    bad(h, "single", f"scales `corral {role}`, which runs exactly once")
        if len(seen.get(role, [])) > 1:
            bad(seen[role][1], "single", f"a second workload runs `corral {role}`")
    for w in seen.get("router", []):
        if w.get("kind") == "Deployment" and \
                ((w.get("spec") or {}).get("strategy") or {}).get("type") != "Recreate":
            bad(w, "single", "router Deployment without strategy Recreate: a rollout would run "
                             "two unconnected routers")
    for role in ("coordinator", "archiver"):
        for w in seen.get(role, []):
            if w.get("kind") != "StatefulSet":
                bad(w, "single", f"`corral {role}` runs in a {w.get('kind')}: a StatefulSet keeps "
                                 f"its claim with it")


# ----------------------------------------------------------------------------- files


def check_files(root: Path, problems: list[Problem]) -> None:
    """Every file is used by some kustomization (or is a tool, or this script)."""
    used: set[Path] = set()
    for kdir in kustomizations(root):
        refs, _ = kustomization_refs(kdir)
        for ref in refs:
            if not ref.exists() and "certs" not in ref.parts:
                problems.append(Problem("files", str((kdir / "kustomization.yaml").relative_to(
                    root)), "Kustomization", "kustomization-lists",
                    f"names {os.path.relpath(ref, root)}, which does not exist"))
            used.add(ref)
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root)
        if path.is_dir() or "__pycache__" in rel.parts or "certs" in rel.parts:
            continue
        if str(rel) in NOT_MANIFESTS or path.name in NOT_MANIFESTS or \
                path.name == "kustomization.yaml" or rel.parts[0] == TOOLS_DIR:
            continue
        if path.resolve() not in used:
            problems.append(Problem("files", str(rel), "-", "kustomization-lists",
                                    "no kustomization.yaml names this file (resources, "
                                    "patches or generators): kubectl apply -k would skip it"))


def tools_rendering(root: Path) -> Rendering | None:
    tools = root / TOOLS_DIR
    if not tools.is_dir():
        return None
    resources, source = [], {}
    for path in sorted(tools.glob("*.yaml")):
        for doc in load_yaml_docs(path):
            resources.append(doc)
            source[(doc.get("kind"), (doc.get("metadata") or {}).get("name"))] = \
                str(path.relative_to(root))
    return Rendering(TOOLS_DIR, resources, source)


# ----------------------------------------------------------------------------- the binary


def check_config_with_binary(help_: CorralHelp, r: Rendering, problems: list[Problem]) -> None:
    """The mounted config files through corral's own parser (unknown keys are errors there)."""
    s = Set(r)
    with tempfile.TemporaryDirectory(prefix="corral-k8s-config-") as tmp:
        for res in s.workloads():
            for c in (pod_spec(res) or {}).get("containers") or []:
                a = parse_corral_args([str(x) for x in c.get("args") or []])
                path = (a.values("config") or [None])[0]
                if not path:
                    continue
                text, _ = read_in_pod(s, res, c, path)
                if text is None:
                    continue
                local = Path(tmp) / res["metadata"]["name"] / Path(path).name
                local.parent.mkdir(parents=True, exist_ok=True)
                local.write_text(text)
                missing = Path(tmp) / "no-such-dataset"
                p = subprocess.run([help_.binary, "--config", str(local), "dataset", "info",
                                    str(missing)], capture_output=True, text=True, timeout=60)
                err = p.stderr
                if "config file" in err:
                    problems.append(Problem(r.name, s.where(res), kind_name(res), "config-file",
                                            f"corral rejects {path}: "
                                            f"{' '.join(err.split())[:500]}"))
                # The coordinator's plan, with the coordinator's own parser and checks (the
                # audit reads it before the dataset).
                if a.role != "coordinator":
                    continue
                try:
                    plan_file = (tomllib.loads(text).get("coordinator") or {}).get("plan_file")
                except tomllib.TOMLDecodeError:
                    continue
                if not plan_file:
                    continue
                plan_path = posixpath.normpath(posixpath.join(posixpath.dirname(path),
                                                              plan_file))
                plan_text, _ = read_in_pod(s, res, c, plan_path)
                if plan_text is None:
                    continue
                local_plan = local.parent / Path(plan_path).name
                local_plan.write_text(plan_text)
                p = subprocess.run([help_.binary, "dataset", "audit", str(missing), "--plan",
                                    str(local_plan)], capture_output=True, text=True,
                                   timeout=60)
                if "plan" in p.stderr and str(missing) not in p.stderr:
                    problems.append(Problem(r.name, s.where(res), kind_name(res), "config-file",
                                            f"corral rejects the plan {plan_path}: "
                                            f"{' '.join(p.stderr.split())[:500]}"))


def check_dockerfile(renders: list[Rendering], problems: list[Problem], report: Report) -> None:
    dockerfile = REPO / "deploy" / "Dockerfile"
    if not dockerfile.exists():
        report.note(f"deploy/Dockerfile is absent: the image's USER and ENTRYPOINT are not "
                    f"compared with runAsUser and the probes' {CORRAL_BIN}")
        return
    user, entry = None, None
    for line in dockerfile.read_text().splitlines():
        m = re.match(r"^\s*USER\s+(\S+)", line, re.I)
        if m:
            user = m.group(1)
        m = re.match(r"^\s*ENTRYPOINT\s+\[\s*\"([^\"]+)\"", line, re.I)
        if m:
            entry = m.group(1)
    if entry and entry != CORRAL_BIN:
        problems.append(Problem("image", "deploy/Dockerfile", "ENTRYPOINT", "image-entrypoint",
                                f"the binary is {entry}; the exec probes run {CORRAL_BIN} "
                                f"(CORRAL_BIN in deploy/k8s/check.py and the manifests)"))
    uid = user.split(":")[0] if user else None
    if uid and uid.isdigit():
        for r in renders:
            for res in r.resources:
                spec = pod_spec(res)
                if spec is None or image_parts(str(((spec.get("containers") or [{}])[0])
                                                   .get("image", "")))[0] != IMAGE_NAME:
                    continue
                want = (spec.get("securityContext") or {}).get("runAsUser")
                if want is not None and str(want) != uid:
                    problems.append(Problem(r.name, r.source.get((res["kind"],
                                                                  res["metadata"]["name"]), "?"),
                                            kind_name(res), "image-user",
                                            f"runAsUser {want}, the image's USER is {user}"))
    elif user:
        report.note(f"deploy/Dockerfile's USER {user} is not numeric: runAsUser in the "
                    f"manifests decides")


# ----------------------------------------------------------------------------- smoke run


def free_port() -> int:
    import socket
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Pod:
    """One workload's first container, laid out under a directory of its own: every mount
    materialized (ConfigMap and Secret entries as files, volumes as directories), and the
    arguments, probes and config files rewritten from cluster addresses to loopback ports."""

    def __init__(self, s: Set, res: dict, root: Path, rewrite):
        self.res, self.name = res, res["metadata"]["name"]
        self.c = (pod_spec(res) or {})["containers"][0]
        self.root = root
        self.rewrite = rewrite
        env = {e["name"]: e for e in self.c.get("env") or []}
        self.env = {}
        for name, e in env.items():
            fp = ((e.get("valueFrom") or {}).get("fieldRef") or {}).get("fieldPath")
            if fp == "metadata.name":
                # A pod's host name is its name; `corral health worker` relies on that.
                import socket
                self.env[name] = socket.gethostname()
            elif "value" in e:
                self.env[name] = str(e["value"])
        for m in self.c.get("volumeMounts") or []:
            target = root / m["mountPath"].lstrip("/")
            target.mkdir(parents=True, exist_ok=True)
            vol = next((v for v in (pod_spec(res) or {}).get("volumes") or []
                        if v["name"] == m["name"]), None)
            sources = []
            if vol and "configMap" in vol:
                sources.append(("ConfigMap", vol["configMap"]["name"], vol["configMap"]))
            if vol and "secret" in vol:
                sources.append(("Secret", vol["secret"]["secretName"], vol["secret"]))
            for src in ((vol or {}).get("projected") or {}).get("sources") or []:
                for kind, key in (("configMap", "ConfigMap"), ("secret", "Secret")):
                    if kind in src:
                        sources.append((key, src[kind]["name"], src[kind]))
            for kind, name, src in sources:
                data = s.object_data(kind, name) or {}
                items = src.get("items") or [{"key": k, "path": k} for k in data]
                for it in items:
                    if it["key"] in data:
                        f = target / it["path"]
                        f.write_text(self.rewrite(data[it["key"]], self))
                        if f.name.endswith("-key.pem"):
                            f.chmod(0o600)

    def argv(self, args: list[str]) -> list[str]:
        out = []
        for a in args:
            a = str(a)
            for name, value in self.env.items():
                a = a.replace(f"$({name})", value)
            out.append(self.rewrite(a, self))
        return out


def smoke_run(binary: str, r: Rendering, report: Report, timeout: float = 30.0) -> list[str]:
    """Runs every role of a rendering on loopback with the binary, exactly as its manifests say
    (arguments, mounted files, probes), and waits until every probe passes. Only 127.0.0.1."""
    import signal
    import time
    import urllib.request
    s = Set(r)
    failures: list[str] = []
    router_port, ports = free_port(), {}
    svc_hosts = sorted(ROUTER_HOSTS, key=len, reverse=True)
    procs: list[tuple[Pod, subprocess.Popen]] = []
    with tempfile.TemporaryDirectory(prefix="corral-k8s-smoke-") as tmp:
        def rewrite(text: str, pod: Pod) -> str:
            for host in svc_hosts:
                text = re.sub(rf"(tcp|tls)/{re.escape(host)}:7447",
                              rf"\g<1>/127.0.0.1:{router_port}", text)
            text = re.sub(r"(tcp|tls)/(0\.0\.0\.0|127\.0\.0\.1):7447",
                          rf"\g<1>/127.0.0.1:{router_port}", text)
            for port, local in ports.items():
                text = re.sub(rf"\b0\.0\.0\.0:{port}\b", f"127.0.0.1:{local}", text)
            # Absolute paths inside the pod -> its directory.
            text = re.sub(r'(?<![\w/.])(/(?:etc/corral|var/lib/corral)(?:/[^\s"\']*)?)',
                          lambda m: str(pod.root) + m.group(1), text)
            return text

        for w in s.workloads():
            for p in container_ports(w):
                if p.get("containerPort") != 7447:
                    ports.setdefault(p["containerPort"], free_port())
        pods = {}
        for w in s.workloads():
            a = parse_corral_args([str(x) for x in (pod_spec(w) or {})["containers"][0]
                                   .get("args") or []])
            pods[a.role] = Pod(s, w, Path(tmp) / w["metadata"]["name"], rewrite)
        order = [role for role in ("router", "coordinator", "archiver", "worker", "gateway")
                 if role in pods]
        logs = Path(tmp) / "logs"
        logs.mkdir()

        def probe_ok(pod: Pod, probe: dict) -> tuple[bool, str]:
            if "exec" in probe:
                cmd = pod.argv(probe["exec"]["command"])
                cmd[0] = binary
                try:
                    p = subprocess.run(cmd, capture_output=True, text=True,
                                       timeout=probe.get("timeoutSeconds", 1) + 5)
                except subprocess.TimeoutExpired:
                    return False, f"{' '.join(cmd)}: timed out"
                return p.returncode == 0, (p.stdout + p.stderr).strip()
            if "httpGet" in probe:
                port = probe["httpGet"]["port"]
                number = next((q["containerPort"] for q in pod.c.get("ports") or []
                               if port in (q.get("name"), q.get("containerPort"))), port)
                url = f"http://127.0.0.1:{ports.get(number, number)}{probe['httpGet']['path']}"
                try:
                    with urllib.request.urlopen(url, timeout=3) as resp:
                        return 200 <= resp.status < 400, f"GET {url}: {resp.status}"
                except OSError as e:
                    return False, f"GET {url}: {e}"
            if "tcpSocket" in probe:
                import socket
                port = router_port if pod is pods.get("router") else probe["tcpSocket"]["port"]
                try:
                    socket.create_connection(("127.0.0.1", port), timeout=2).close()
                    return True, f"tcp 127.0.0.1:{port}"
                except OSError as e:
                    return False, f"tcp 127.0.0.1:{port}: {e}"
            return True, "no probe"

        try:
            for role in order:
                pod = pods[role]
                argv = [binary] + pod.argv(pod.c.get("args") or [])
                log = open(logs / f"{role}.log", "w")
                procs.append((pod, subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                                    cwd=pod.root, env={**os.environ, **pod.env},
                                                    start_new_session=True)))
                report.note(f"smoke {r.name}: started {role}: {' '.join(argv[1:])}")
                probes = [(n, pod.c[n]) for n in ("startupProbe", "readinessProbe",
                                                  "livenessProbe") if n in pod.c]
                for name, probe in probes:
                    deadline, ok, detail = time.monotonic() + timeout, False, ""
                    while time.monotonic() < deadline:
                        if procs[-1][1].poll() is not None:
                            detail = f"{role} exited {procs[-1][1].returncode}"
                            break
                        ok, detail = probe_ok(pod, probe)
                        if ok:
                            break
                        time.sleep(1)
                    if ok:
                        report.note(f"smoke {r.name}: {role} {name} passes ({detail[:120]})")
                    else:
                        tail = (logs / f"{role}.log").read_text()[-1500:]
                        failures.append(f"smoke {r.name}: {role} {name} never passed: "
                                        f"{detail[:400]}\n--- {role} log (end) ---\n{tail}")
            # Every process still running at the end.
            time.sleep(2)
            for pod, proc in procs:
                if proc.poll() is not None:
                    tail = (logs / f"{pod.name}.log").read_text()[-1500:] if \
                        (logs / f"{pod.name}.log").exists() else ""
                    failures.append(f"smoke {r.name}: {pod.name} exited {proc.returncode}\n{tail}")
        finally:
            for _, proc in reversed(procs):
                if proc.poll() is None:
                    os.killpg(proc.pid, signal.SIGTERM)
            for _, proc in procs:
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
    return failures


def smoke(args, report: Report) -> int:
    binary = find_binary(args.binary)
    if not binary:
        print("check.py --smoke: no corral binary (target/debug/corral, target/release/corral "
              "or --binary)", file=sys.stderr)
        return 2
    root = Path(args.dir)
    failures = []
    with tempfile.TemporaryDirectory(prefix="corral-k8s-smoke-tree-") as tmp:
        tree = Path(tmp) / "k8s"
        shutil.copytree(root, tree, ignore=shutil.ignore_patterns("__pycache__", "certs"))
        gen = REPO / "deploy" / "tls" / "gen-certs.sh"
        targets = [("base", tree)]
        if gen.exists() and shutil.which("openssl") and (tree / "overlays" / "tls").is_dir():
            subprocess.run(["bash", str(gen), str(tree / "components" / "tls" / "certs"),
                            "--router-name", f"{ROUTER_SERVICE}.{NAMESPACE}.svc.cluster.local",
                            "coordinator", "archiver", "gateway", "worker-w1", "worker-w2"],
                           check=True, capture_output=True)
            targets.append((TLS, tree / "overlays" / "tls"))
        else:
            report.note("smoke: overlays/tls skipped (needs deploy/tls/gen-certs.sh and openssl)")
        kubectl = shutil.which("kubectl")
        for name, target in targets:
            resources, err = kustomize(kubectl, target) if kubectl else \
                render_fallback(tree, target, report)
            if resources is None:
                failures.append(f"smoke {name}: does not render: {err}")
                continue
            failures += smoke_run(binary, Rendering(name, resources, {}), report)
    for f in failures:
        print(f"FAIL {f}")
    names = ", ".join(n for n, _ in targets)
    if failures:
        print(f"check.py --smoke: {len(failures)} failure(s)")
        return 1
    print(f"check.py --smoke: every role of {names} started from its manifest's arguments and "
          f"files, and every probe passed ({binary}, loopback only)")
    return 0


# ----------------------------------------------------------------------------- main


def run_checks(root: Path, binary: str | None, version: str, report: Report,
               use_binary: bool = True) -> tuple[list[Problem], list[Rendering]]:
    problems: list[Problem] = []
    check_files(root, problems)
    renders = renderings(root, report, problems)
    help_ = None
    if use_binary:
        binary = find_binary(binary)
        if binary:
            try:
                help_ = load_help(binary)
            except (RuntimeError, OSError, subprocess.TimeoutExpired) as e:
                problems.append(Problem("binary", binary, "-", "flags", str(e)))
        else:
            report.note("no corral binary (target/debug/corral, target/release/corral or "
                        "--binary): the flags of each role and the config files are not checked "
                        "against corral itself")
    base_set = None
    for r in renders:
        check_schema(r, problems, version)
        check_set(r, problems, help_)
        if r.name == "base":
            base_set = Set(r)
        if help_:
            check_config_with_binary(help_, r, problems)
    tools = tools_rendering(root)
    if tools:
        check_schema(tools, problems, version)
        check_set(tools, problems, help_, standalone=True, base=base_set)
        for res in tools.resources:
            spec = pod_spec(res) or {}
            for v in spec.get("volumes") or []:
                pvc = v.get("persistentVolumeClaim")
                if pvc and not pvc.get("readOnly"):
                    problems.append(Problem(TOOLS_DIR, tools.source.get(
                        (res["kind"], res["metadata"]["name"]), "?"), kind_name(res),
                        "dataset-owner", f"volume {v.get('name')} mounts claim "
                                         f"{pvc.get('claimName')} writable"))
    return problems, renders


def main_check(args) -> int:
    report = Report()
    problems, renders = run_checks(Path(args.dir), args.binary, args.kube_version, report)
    check_dockerfile(renders, problems, report)
    resources = sum(len(r.resources) for r in renders)
    # The same problem in several renderings (a base file each overlay includes) is one line.
    grouped: dict[tuple[str, str, str, str], list[str]] = {}
    for p in problems:
        grouped.setdefault((p.where, p.obj, p.rule, p.message), []).append(p.rendering)
    for (where, obj, rule, message), names_ in grouped.items():
        print(f"FAIL [{', '.join(dict.fromkeys(names_))}] {where}: {obj}: [{rule}] {message}")
    names = ", ".join(r.name for r in renders)
    if problems:
        print(f"check.py: {len(problems)} problem(s) in {len(renders)} renderings ({names})")
        return 1
    print(f"check.py: {len(renders)} renderings ({names}) + {TOOLS_DIR}/, {resources} resources: "
          f"schemas (Kubernetes {args.kube_version}, strict) and cross-references OK")
    return 0


# ----------------------------------------------------------------------------- self-test


FAKE_HELP = {
    # clap's layout, trimmed to what the roles accept (crates/corral-cli/src/args.rs): the
    # self-test's stand-in when no corral binary is built.
    "": """corral: collect robot demonstrations from many operators at once.

Usage: corral [OPTIONS] <COMMAND>

Commands:
  up           Run everything on this machine
  router       A Zenoh router
  coordinator  The coordinator
  worker       A simulator worker
  archiver     The archiver
  teleop       A teleop client
  status       Ask the coordinator how collection stands
  gateway      The web teleop page
  health       Check that a role is up (container health checks): exit 0 if healthy
  help         Print this message or the help of the given subcommand(s)

Options:
      --config <CONFIG>  Configuration file (TOML) [env: CORRAL_CONFIG=]
  -v, --verbose...       More logging
      --robots <ROBOTS>  A directory of extra robots [env: CORRAL_ROBOTS=]
  -h, --help             Print help
  -V, --version          Print version
""",
    "bus": """      --mode <MODE>          Zenoh mode: peer, client or router
      --connect <CONNECT>    Endpoint to connect to
      --listen <LISTEN>      Endpoint to listen on
      --multicast-scouting   Turn on multicast scouting
      --zenoh-config <ZENOH_CONFIG>
          A full Zenoh JSON5 config file
      --tls-dir <TLS_DIR>    Mutual TLS: the directory of certificates
      --identity <IDENTITY>  This role's identity under --tls-dir
      --insecure             Allow plain tcp/ beyond loopback [env: CORRAL_INSECURE=]
""",
    "global": """      --config <CONFIG>  Configuration file (TOML) [env: CORRAL_CONFIG=]
  -v, --verbose...       More logging
      --robots <ROBOTS>  A directory of extra robots [env: CORRAL_ROBOTS=]
  -h, --help             Print help
""",
    "router": "      --access-control  Enforce corral's access control\n"
              "      --acl-operator <ACL_OPERATORS>  Another operator id\n"
              "      --acl-worker <ACL_WORKERS>  A worker id\n",
    "coordinator": "      --lockstep  Sessions run in lockstep\n",
    "worker": "      --id <ID>              Worker id\n      --capacity <CAPACITY>  Sessions\n",
    "archiver": "      --out <OUT>  Dataset directory\n",
    "status": "      --json  Print JSON\n      --timeout-s <TIMEOUT_S>  Seconds [default: 5]\n",
    "teleop": "      --bot  Scripted\n      --operator <OPERATOR>  Operator id\n",
    "gateway": """      --listen <LISTEN>    Address the page is served on [default: 127.0.0.1:8090]
      --connect <CONNECT>  Zenoh endpoint of the router
      --zenoh-config <ZENOH_CONFIG>  A full Zenoh JSON5 config file
      --tls-dir <TLS_DIR>  Mutual TLS to the router
      --identity <IDENTITY>  The gateway's identity [default: gateway]
      --max-connections <MAX_CONNECTIONS>  Browser tabs driving at once [default: 64]
""",
    "health": """Check that a role is up

Usage: corral health [OPTIONS] <COMMAND>

Commands:
  router       The router accepts a client session
  coordinator  The coordinator answers a status request
  archiver     The archiver's liveliness token is on the bus
  worker       A worker's liveliness token is on the bus
  http         An HTTP endpoint answers with a 2xx status
  help         Print this message or the help of the given subcommand(s)

Options:
      --config <CONFIG>  Configuration file (TOML) [env: CORRAL_CONFIG=]
  -h, --help             Print help
""",
}


def write_fake_binary(path: Path) -> None:
    """A stand-in for target/debug/corral that answers --help like clap does."""
    pages = {}
    for role in ("router", "coordinator", "worker", "archiver", "status", "teleop", "gateway"):
        bus = "" if role == "gateway" else FAKE_HELP["bus"]
        pages[role] = (f"Usage: corral {role} [OPTIONS]\n\nOptions:\n{bus}{FAKE_HELP[role]}"
                       f"{FAKE_HELP['global']}")
    pages["health"] = FAKE_HELP["health"]
    timeout = "      --timeout-s <TIMEOUT_S>  Unhealthy after this many seconds [default: 5]\n"
    for sub in ("router", "coordinator", "archiver", "worker"):
        extra = "      --id <ID>  The worker's id\n" if sub == "worker" else ""
        pages[f"health {sub}"] = (f"Usage: corral health {sub} [OPTIONS]\n\nOptions:\n"
                                  f"{FAKE_HELP['bus']}{timeout}{extra}{FAKE_HELP['global']}")
    pages["health http"] = (f"Usage: corral health http [OPTIONS] <ADDR>\n\nOptions:\n"
                            f"      --path <PATH>  Path to request [default: /]\n{timeout}"
                            f"{FAKE_HELP['global']}")
    path.write_text(f"""#!{sys.executable}
import sys
top = {FAKE_HELP[''].rstrip()!r}
pages = {pages!r}
args = [a for a in sys.argv[1:] if a != "--help"]
if not args:
    print(top)
elif " ".join(args) in pages:
    print(pages[" ".join(args)])
elif args[0] == "--config":
    sys.stderr.write("Error: dataset not found\\n")
    sys.exit(1)
else:
    sys.stderr.write("error: unrecognized subcommand\\n")
    sys.exit(2)
""")
    path.chmod(0o755)


TLS = "overlays/tls"


def self_test(args) -> int:
    """Each broken variant must be caught by its rule; the pristine set must pass."""
    report = Report(quiet=True)
    root = Path(args.dir)
    with tempfile.TemporaryDirectory(prefix="corral-k8s-selftest-") as tmp:
        binary = None if args.fake_binary else find_binary(args.binary)
        if binary is None:
            binary = str(Path(tmp) / "corral")
            write_fake_binary(Path(binary))
            print("self-test: no corral binary built: flags are checked against a stand-in "
                  "with clap's help layout")
        else:
            print(f"self-test: flags are checked against {binary}")
        help_ = load_help(binary)
        problems: list[Problem] = []
        renders = renderings(root, report, problems)
        base = next((r for r in renders if r.name == "base"), None)
        if base is None or problems:
            for p in problems:
                print(f"FAIL {p}")
            print("self-test: the base does not render; nothing to break")
            return 1

        def run(resources, name="self-test") -> list[Problem]:
            r = Rendering(name, resources, base.source)
            found: list[Problem] = []
            check_schema(r, found, args.kube_version)
            check_set(r, found, help_)
            return found

        def find(resources, kind, name):
            for res in resources:
                if res.get("kind") == kind and res["metadata"]["name"] == name:
                    return res
            raise KeyError(f"{kind}/{name} not in the base")

        def container(resources, kind, name):
            return pod_spec(find(resources, kind, name))["containers"][0]

        def set_config(resources, key, text):
            find(resources, "ConfigMap", "corral-config")["data"][key] = text

        cases = []

        def case(title, rule, obj, on="base"):
            def deco(fn):
                cases.append((title, rule, obj, fn, on))
                return fn
            return deco

        @case("mismatched selector", "selector", "Deployment/worker")
        def _(rs):
            find(rs, "Deployment", "worker")["spec"]["selector"]["matchLabels"][
                "app.kubernetes.io/component"] = "workers"

        @case("Service selecting nothing", "service-selector", "Service/router")
        def _(rs):
            find(rs, "Service", "router")["spec"]["selector"]["app.kubernetes.io/component"] = \
                "routr"

        @case("Service port on no container", "service-port", "Service/gateway")
        def _(rs):
            find(rs, "Service", "gateway")["spec"]["ports"][0]["targetPort"] = "web"

        @case("missing ConfigMap", "volume-ref", "StatefulSet/archiver")
        def _(rs):
            for v in pod_spec(find(rs, "StatefulSet", "archiver"))["volumes"]:
                if "configMap" in v:
                    v["configMap"]["name"] = "corral-configuration"

        @case("missing key of the operators Secret", "volume-ref", "StatefulSet/coordinator")
        def _(rs):
            s = find(rs, "Secret", "corral-operators")
            s["data"] = {"operators.toml": s["data"]["coordinator.toml"]}

        @case("mount without a volume", "volume-ref", "Deployment/worker")
        def _(rs):
            container(rs, "Deployment", "worker")["volumeMounts"].append(
                {"name": "cache", "mountPath": "/var/cache/corral"})

        @case("bad schema field", "schema", "Deployment/router")
        def _(rs):
            container(rs, "Deployment", "router")["livenesProbe"] = {"tcpSocket": {"port": 7447}}

        @case("bad schema type", "schema", "StatefulSet/coordinator")
        def _(rs):
            find(rs, "StatefulSet", "coordinator")["spec"]["replicas"] = "one"

        @case("client connecting elsewhere", "connect", "Deployment/worker")
        def _(rs):
            a = container(rs, "Deployment", "worker")["args"]
            a[a.index("--connect") + 1] = "tcp/10.0.0.1:7447"

        @case("client without --connect", "connect", "Deployment/gateway")
        def _(rs):
            a = container(rs, "Deployment", "gateway")["args"]
            i = a.index("--connect")
            del a[i:i + 2]

        @case("wrong router port", "connect", "StatefulSet/archiver")
        def _(rs):
            a = container(rs, "StatefulSet", "archiver")["args"]
            a[a.index("--connect") + 1] = "tcp/router.corral.svc.cluster.local:7448"

        @case("tls/ to a tcp/ router", "connect", "StatefulSet/coordinator")
        def _(rs):
            a = container(rs, "StatefulSet", "coordinator")["args"]
            a[a.index("--connect") + 1] = "tls/router.corral.svc.cluster.local:7447"

        @case("multicast scouting on", "no-multicast", "Deployment/worker")
        def _(rs):
            container(rs, "Deployment", "worker")["args"].append("--multicast-scouting")

        @case("peer mode", "client-mode", "StatefulSet/archiver")
        def _(rs):
            container(rs, "StatefulSet", "archiver")["args"] += ["--mode", "peer"]

        @case("config file without [bus] mode (peer)", "config-bus", "Deployment/worker")
        def _(rs):
            cm = find(rs, "ConfigMap", "corral-config")
            set_config(rs, "corral.toml", cm["data"]["corral.toml"].replace(
                'mode = "client"', ""))

        @case("config file connecting elsewhere", "config-bus", "StatefulSet/archiver")
        def _(rs):
            cm = find(rs, "ConfigMap", "corral-config")
            set_config(rs, "corral.toml", cm["data"]["corral.toml"].replace(
                "tcp/router.corral.svc.cluster.local:7447", "tcp/192.0.2.1:7447"))

        @case("unknown flag (checked with the binary)", "flags", "Deployment/worker")
        def _(rs):
            container(rs, "Deployment", "worker")["args"] += ["--spool", "/tmp"]

        @case("flag of another role", "flags", "StatefulSet/archiver")
        def _(rs):
            container(rs, "StatefulSet", "archiver")["args"] += ["--capacity", "4"]

        @case("$(VAR) without env", "env-var", "Deployment/worker")
        def _(rs):
            container(rs, "Deployment", "worker")["env"] = []

        @case("shared worker id", "worker-id", "Deployment/worker")
        def _(rs):
            a = container(rs, "Deployment", "worker")["args"]
            a[a.index("--id") + 1] = "worker-1"

        @case("coordinator state off its claim", "durable-path", "StatefulSet/coordinator")
        def _(rs):
            pod_spec(find(rs, "StatefulSet", "coordinator"))["containers"][0]["volumeMounts"] = [
                m for m in container(rs, "StatefulSet", "coordinator")["volumeMounts"]
                if m["name"] != "state"] + [{"name": "tmp", "mountPath": "/var/lib/corral/state"}]
            find(rs, "StatefulSet", "coordinator")["spec"]["volumeClaimTemplates"] = []

        @case("spool volume smaller than spool_max_bytes", "durable-path", "Deployment/worker")
        def _(rs):
            for v in pod_spec(find(rs, "Deployment", "worker"))["volumes"]:
                if v["name"] == "spool":
                    v["emptyDir"]["sizeLimit"] = "1Gi"

        @case("dataset mounted by a worker", "dataset-owner", "Deployment/worker")
        def _(rs):
            spec = pod_spec(find(rs, "Deployment", "worker"))
            spec["volumes"].append({"name": "dataset", "persistentVolumeClaim": {
                "claimName": "dataset-archiver-0"}})
            spec["containers"][0]["volumeMounts"].append(
                {"name": "dataset", "mountPath": "/data"})

        @case("two coordinators", "single", "StatefulSet/coordinator")
        def _(rs):
            find(rs, "StatefulSet", "coordinator")["spec"]["replicas"] = 2

        @case("not the corral image", "image", "Deployment/gateway")
        def _(rs):
            container(rs, "Deployment", "gateway")["image"] = "nginx:1.27"

        @case(":latest pulled from a registry", "image", "Deployment/router")
        def _(rs):
            del container(rs, "Deployment", "router")["imagePullPolicy"]

        @case("writable root filesystem", "security", "StatefulSet/archiver")
        def _(rs):
            container(rs, "StatefulSet", "archiver")["securityContext"][
                "readOnlyRootFilesystem"] = False

        @case("capabilities kept", "security", "Deployment/worker")
        def _(rs):
            container(rs, "Deployment", "worker")["securityContext"]["capabilities"] = {}

        @case("no memory limit", "resources", "Deployment/router")
        def _(rs):
            del container(rs, "Deployment", "router")["resources"]["limits"]["memory"]

        @case("probe through a shell", "probe-exec", "StatefulSet/coordinator")
        def _(rs):
            container(rs, "StatefulSet", "coordinator")["readinessProbe"]["exec"]["command"] = [
                "sh", "-c", "corral status --json"]

        @case("probe timeout below --timeout-s", "probe-exec", "StatefulSet/coordinator")
        def _(rs):
            container(rs, "StatefulSet", "coordinator")["readinessProbe"]["timeoutSeconds"] = 2

        @case("probe on an undeclared port", "probe-port", "Deployment/router")
        def _(rs):
            container(rs, "Deployment", "router")["livenessProbe"] = {"tcpSocket": {"port": 7448}}

        @case("worker probe looking for another id", "probe-id", "Deployment/worker")
        def _(rs):
            a = container(rs, "Deployment", "worker")["args"]
            a[a.index("--id") + 1] = "$(NODE_NAME)"
            container(rs, "Deployment", "worker")["env"].append(
                {"name": "NODE_NAME", "valueFrom": {"fieldRef": {"fieldPath": "spec.nodeName"}}})

        @case("HPA target missing", "hpa-target", "HorizontalPodAutoscaler/worker")
        def _(rs):
            find(rs, "HorizontalPodAutoscaler", "worker")["spec"]["scaleTargetRef"]["kind"] = \
                "StatefulSet"

        @case("StatefulSet without its Service", "statefulset-service", "StatefulSet/archiver")
        def _(rs):
            find(rs, "StatefulSet", "archiver")["spec"]["serviceName"] = "archive"

        @case("wrong namespace", "namespace", "Deployment/gateway")
        def _(rs):
            find(rs, "Deployment", "gateway")["metadata"]["namespace"] = "default"

        @case("TLS client without certificates", "tls-files", "StatefulSet/archiver", on=TLS)
        def _(rs):
            a = container(rs, "StatefulSet", "archiver")["args"]
            i = a.index("--tls-dir")
            del a[i:i + 2]

        @case("TLS certificate missing from the Secret", "tls-files", "StatefulSet/worker-w1",
              on=TLS)
        def _(rs):
            del find(rs, "Secret", "corral-tls")["data"]["worker-w1-key.pem"]

        @case("worker presenting another worker's certificate", "worker-identity",
              "StatefulSet/worker-w2", on=TLS)
        def _(rs):
            container(rs, "StatefulSet", "worker-w2")["args"] += ["--identity", "worker-w1"]

        @case("TLS workers as replicas of one pod", "worker-identity", "StatefulSet/worker-w1",
              on=TLS)
        def _(rs):
            find(rs, "StatefulSet", "worker-w1")["spec"]["replicas"] = 2

        @case("access control admitting a worker that does not run", "acl", "Deployment/router",
              on=TLS)
        def _(rs):
            a = container(rs, "Deployment", "router")["args"]
            a[a.index("--acl-worker") + 1] = "w1,w2,w9"

        @case("access control without workers", "acl", "Deployment/router", on=TLS)
        def _(rs):
            a = container(rs, "Deployment", "router")["args"]
            i = a.index("--acl-worker")
            del a[i:i + 2]

        @case("insecure left on under TLS", "insecure", "StatefulSet/coordinator", on=TLS)
        def _(rs):
            container(rs, "StatefulSet", "coordinator")["env"][0]["value"] = "true"

        @case("plain tcp/ across the cluster without --insecure", "insecure",
              "StatefulSet/archiver")
        def _(rs):
            container(rs, "StatefulSet", "archiver")["env"] = []

        @case("TLS probe without an identity", "tls-files", "StatefulSet/coordinator", on=TLS)
        def _(rs):
            cmd = container(rs, "StatefulSet", "coordinator")["readinessProbe"]["exec"]["command"]
            i = cmd.index("--identity")
            del cmd[i:i + 2]

        @case("access control without the registry", "acl", "Deployment/router", on=TLS)
        def _(rs):
            a = container(rs, "Deployment", "router")["args"]
            i = a.index("--config")
            del a[i:i + 2]

        @case("access control admitting other operators", "acl", "Deployment/router", on=TLS)
        def _(rs):
            container(rs, "Deployment", "router")["args"] += ["--acl-operator", "mallory"]

        tls = next((r for r in renders if r.name == TLS), None)
        passed = failed = skipped = 0
        kubectl = shutil.which("kubectl")
        for name, rendering in (("base", base), (TLS, tls)):
            if rendering is None:
                if kubectl:
                    failed += 1
                    print(f"FAIL {name} did not render")
                continue
            pristine = run(copy.deepcopy(rendering.resources), name)
            if pristine:
                failed += 1
                print(f"FAIL the unbroken {name} is not clean:")
                for p in pristine:
                    print(f"       {p}")
            else:
                passed += 1
                print(f"ok   the unbroken {name} passes every rule")
        for title, rule, obj, fn, on in cases:
            rendering = base if on == "base" else tls
            if rendering is None:
                if kubectl:
                    failed += 1
                    print(f"FAIL {title}: {on} did not render")
                else:
                    skipped += 1
                    print(f"skip {title}: {on} needs kubectl to render")
                continue
            rs = copy.deepcopy(rendering.resources)
            fn(rs)
            found = run(rs)
            hit = [p for p in found if p.rule == rule and p.obj == obj]
            if hit:
                passed += 1
                print(f"ok   {title}: caught as [{rule}] {obj}: {hit[0].message[:110]}")
            else:
                failed += 1
                print(f"FAIL {title}: expected [{rule}] on {obj}, got "
                      f"{[f'[{p.rule}] {p.obj}' for p in found] or 'nothing'}")

        # Files: a manifest no kustomization names.
        tree = Path(tmp) / "tree"
        shutil.copytree(root, tree, ignore=shutil.ignore_patterns("__pycache__", "certs"))
        (tree / "base" / "stray.yaml").write_text("apiVersion: v1\nkind: ConfigMap\n"
                                                  "metadata: {name: stray}\n")
        file_problems: list[Problem] = []
        check_files(tree, file_problems)
        if any(p.rule == "kustomization-lists" and p.where == "base/stray.yaml"
               for p in file_problems):
            passed += 1
            print("ok   file no kustomization names: caught as [kustomization-lists] "
                  "base/stray.yaml")
        else:
            failed += 1
            print(f"FAIL file no kustomization names: got {[str(p) for p in file_problems]}")

        # A kustomization that does not build (a patch's test op on a changed argument).
        if not kubectl:
            skipped += 1
            print("skip tls patch on a changed argument: needs kubectl")
        else:
            k = tree / "components" / "tls" / "kustomization.yaml"
            k.write_text(k.read_text().replace("value: tcp/0.0.0.0:7447",
                                               "value: tcp/0.0.0.0:7000"))
            render_problems: list[Problem] = []
            renderings(tree, Report(quiet=True), render_problems)
            if any(p.rule == "kustomize" and p.rendering == TLS for p in render_problems):
                passed += 1
                print("ok   tls patch on a changed argument: caught as [kustomize] overlays/tls")
            else:
                failed += 1
                print(f"FAIL tls patch on a changed argument: got "
                      f"{[str(p) for p in render_problems]}")

    print(f"self-test: {passed} passed, {failed} failed" +
          (f", {skipped} skipped" if skipped else ""))
    return 1 if failed else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--self-test", action="store_true",
                        help="break the manifests on purpose and check every break is caught")
    parser.add_argument("--binary", help="the corral binary whose --help decides which flags "
                                         "exist (default: target/debug/corral or "
                                         "target/release/corral if built)")
    parser.add_argument("--kube-version", default=KUBE_VERSION,
                        help=f"Kubernetes version of the schemas (default {KUBE_VERSION})")
    parser.add_argument("--dir", default=str(HERE), help=argparse.SUPPRESS)
    parser.add_argument("--fake-binary", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--smoke", action="store_true",
                        help="run every role of the base and the tls overlay on loopback with "
                             "the built binary, from the manifests' arguments, mounted files and "
                             "probes, until every probe passes")
    args = parser.parse_args()
    import importlib.util
    if importlib.util.find_spec("kubernetes_validate") is None:
        print(f"check.py: the schemas come from the PyPI package kubernetes-validate: "
              f"python3 -m pip install '{KUBERNETES_VALIDATE}'", file=sys.stderr)
        return 2
    if args.smoke:
        return smoke(args, Report())
    return self_test(args) if args.self_test else main_check(args)


if __name__ == "__main__":
    sys.exit(main())
