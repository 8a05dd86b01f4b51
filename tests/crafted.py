"""Crafted checkpoints, as an attacker would make them from a real one: members added,
replaced or renamed, the manifest and the integrity record rewritten to match ("rehashed"),
so that only the layout checks (``vbc_trl.store.archive_layout``) or a signature stand between the
file and the readers. Every payload, if it ran, would create the file ``canary``; the tests
assert it never appears.

``CRAFTS`` maps each vector to ``(make(checkpoint, out, canary) -> path, words the refusal
must hold)``."""

from __future__ import annotations

import json
import pickle
import stat
import zipfile
from pathlib import Path

from vbc_trl.store.checkpoint_archive import add_integrity_record


class Payload:
    """Unpickled, it opens (creates) ``path`` for writing: the canary."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return open, (self.path, "w")


def members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as archive:
        return {info.filename: archive.read(info) for info in archive.infolist()}


def manifest(path: Path) -> dict:
    return json.loads(members(path)["manifest.json"])


def folder(path: Path, component: str) -> str:
    return manifest(path)["components"][component]["path"]


def write(out: Path, entries: list[tuple[zipfile.ZipInfo | str, bytes]], *, rehash: bool = True) -> Path:
    """An archive of ``entries`` (in order; a ``ZipInfo`` keeps its flags), with a new
    integrity record when ``rehash``."""
    with zipfile.ZipFile(out, "w") as archive:
        for info, data in entries:
            name = info.filename if isinstance(info, zipfile.ZipInfo) else info
            if name == "vbc_integrity.json" and rehash:
                continue
            archive.writestr(info, data)
    if rehash:
        add_integrity_record(out)
    return out


def edited(path: Path, out: Path, changes: dict[str, bytes | None], *, listed: dict[str, list[str]] | None = None,
           rehash: bool = True) -> Path:
    """``path`` with members replaced, added (bytes) or dropped (``None``); ``listed``: files
    added to components' manifest entries (``{component: [file, ...]}``)."""
    old = members(path)
    if listed:
        man = json.loads(old["manifest.json"])
        for component, files in listed.items():
            man["components"][component]["files"] += files
        changes = {**changes, "manifest.json": json.dumps(man).encode()}
    entries = [(name, changes.get(name, data)) for name, data in old.items()]
    entries += [(name, data) for name, data in changes.items() if name not in old]
    return write(out, [(n, d) for n, d in entries if d is not None], rehash=rehash)


def json_edit(path: Path, member: str, edit) -> bytes:
    value = json.loads(members(path)[member])
    edit(value)
    return json.dumps(value).encode()


def nontensor(path: Path, out: Path, canary: Path, component: str = "policy") -> Path:
    """tensordict's ``NonTensorData`` layout, as ``tensordict.save`` writes it, inside
    ``component``'s state (the entry ``zz`` in ``state/meta.json``, ``state/zz/meta.json``,
    ``state/zz/other.pickle``), listed in the manifest: what tensordict would unpickle."""
    base = folder(path, component)
    meta = {"_type": "<class 'tensordict.tensorclass.NonTensorData'>", "_metadata": None, "_is_non_tensor": True}
    added = {f"{base}/state/zz/meta.json": json.dumps(meta).encode(),
             f"{base}/state/zz/other.pickle": pickle.dumps(Payload(canary)),
             f"{base}/state/meta.json": json_edit(path, f"{base}/state/meta.json",
                                                  lambda m: m.update(zz={"type": "NonTensorData"}))}
    return edited(path, out, added, listed={component: ["state/zz/meta.json", "state/zz/other.pickle"]})


def extract_state(path: Path, component: str, out: Path) -> Path:
    """``component``'s ``state/`` folder of the archive ``path``, written out as files into
    ``out`` (what ``torchrl.checkpoint`` hands to ``tensordict.load``)."""
    base = f"{folder(path, component)}/state/"
    for name, data in members(path).items():
        if name.startswith(base):
            (out / name[len(base):]).parent.mkdir(parents=True, exist_ok=True)
            (out / name[len(base):]).write_bytes(data)
    return out


def torch_payload(path: Path, out: Path, canary: Path, component: str = "policy") -> Path:
    """``component``'s state as ``state.pt`` (torch's pickle format) holding the payload."""
    base = folder(path, component)
    changes = {name: None for name in members(path) if name.startswith(f"{base}/state")}
    changes[f"{base}/state.pt"] = pickle.dumps(Payload(canary))

    def edit(man):
        man["components"][component]["files"] = ["state.pt"]

    changes["manifest.json"] = json_edit(path, "manifest.json", edit)
    return edited(path, out, changes)


def meta_edit(component: str, edit):
    """A craft that edits ``component``'s ``state/meta.json`` and rehashes."""
    def make(path: Path, out: Path, canary: Path) -> Path:
        name = f"{folder(path, component)}/state/meta.json"
        return edited(path, out, {name: json_edit(path, name, edit)})
    return make


def schema_edit(component: str, node: dict):
    """A craft whose ``component`` ``state.json`` gets ``node`` as its first item's value."""
    def make(path: Path, out: Path, canary: Path) -> Path:
        name = f"{folder(path, component)}/state.json"
        return edited(path, out, {name: json_edit(path, name, lambda v: v["items"][0].__setitem__(1, node))})
    return make


def first_tensor(meta: dict) -> str:
    return sorted(k for k in meta if k.startswith("tensor_"))[0]


def renamed(new_name):
    """The policy's ``state.json`` under the name ``new_name(folder)``, in the manifest too."""
    def make(path: Path, out: Path, canary: Path) -> Path:
        base = folder(path, "policy")
        old = members(path)
        name = new_name(base)
        changes = {f"{base}/state.json": None, name: old[f"{base}/state.json"]}
        return edited(path, out, changes)
    return make


def zip_bomb(path: Path, out: Path, canary: Path) -> Path:
    """The config part deflated: 64 MiB of spaces after its JSON, some kilobytes compressed."""
    name = f"{folder(path, 'config')}/value.json"
    old = members(path)
    entries = []
    for member, data in old.items():
        info = zipfile.ZipInfo(member)
        if member == name:
            info.compress_type = zipfile.ZIP_DEFLATED
            data = data + b" " * (64 << 20)
        entries.append((info, data))
    return write(out, entries)


def symlink(path: Path, out: Path, canary: Path) -> Path:
    """A policy tensor file as a symbolic link entry pointing to ``canary``."""
    base = folder(path, "policy")
    tensor = sorted(m for m in members(path) if m.startswith(f"{base}/state/tensor_"))[0]
    entries = []
    for member, data in members(path).items():
        info = zipfile.ZipInfo(member)
        if member == tensor:
            info.external_attr = (stat.S_IFLNK | 0o777) << 16
            data = str(canary).encode()
        entries.append((info, data))
    return write(out, entries)


def duplicate(path: Path, out: Path, canary: Path) -> Path:
    """The progress part twice: the reader of one name would see the other's bytes."""
    import warnings

    name = f"{folder(path, 'progress')}/value.json"
    old = members(path)
    entries = list(old.items()) + [(name, json_edit(path, name, lambda v: v.update(epoch=0)))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # zipfile's "Duplicate name"
        return write(out, entries, rehash=False)


def deep_json(depth: int):
    def make(path: Path, out: Path, canary: Path) -> Path:
        name = f"{folder(path, 'metrics')}/value.json"
        return edited(path, out, {name: b"[" * depth + b"]" * depth})
    return make


def huge_json(path: Path, out: Path, canary: Path) -> Path:
    """A metrics part of 65 MiB: a string of that length."""
    name = f"{folder(path, 'metrics')}/value.json"
    return edited(path, out, {name: b'{"x": "' + b"a" * (65 << 20) + b'"}'})


def huge_shape(path: Path, out: Path, canary: Path) -> Path:
    """A tensor declared 2**40 x 2**20 floats, its file unchanged: nothing must allocate it."""
    def edit(meta):
        meta[first_tensor(meta)]["shape"] = [1 << 30, 1 << 20]
    return meta_edit("policy", edit)(path, out, canary)


def unknown_component(path: Path, out: Path, canary: Path) -> Path:
    def edit(man):
        man["components"]["zz"] = {"adapter": "torchrl.json", "adapter_version": 1, "files": ["value.json"],
                                   "path": "components/0099-zz"}
    return edited(path, out, {"components/0099-zz/value.json": b"{}",
                              "manifest.json": json_edit(path, "manifest.json", edit)})


def other_adapter(path: Path, out: Path, canary: Path) -> Path:
    def edit(man):
        man["components"]["policy"]["adapter"] = "torchrl.dump_load"
    return edited(path, out, {"manifest.json": json_edit(path, "manifest.json", edit)})


def unlisted_member(path: Path, out: Path, canary: Path) -> Path:
    return edited(path, out, {f"{folder(path, 'policy')}/state/tensor_99999999.memmap": b"\0" * 4})


def _custom_type(meta):
    meta["_type"], meta["_class"] = "<class 'os._wrap_close'>", "os:_wrap_close"


def _nested_entry(meta):
    meta["zz"] = {"_type": "<class 'tensordict.tensorclass.NonTensorData'>", "shape": []}


def _dtype(meta):
    meta[first_tensor(meta)]["dtype"] = "torch.complex128"


def _shape(meta):
    meta[first_tensor(meta)]["shape"] = [1000, 1000]


#: Each vector: how it is made, and words the one-line refusal holds.
CRAFTS = {
    "nontensor_pickle": (nontensor, "is not a name vbc-trl writes"),
    "torch_pickle": (torch_payload, "is not a name vbc-trl writes"),
    "custom_class_meta": (meta_edit("policy", _custom_type), "a plain TensorDict has"),
    "nontensor_meta_entry": (meta_edit("policy", _nested_entry), "that is not a tensor"),
    "tensor_dtype": (meta_edit("policy", _dtype), "has dtype 'torch.complex128'"),
    "shape_not_its_bytes": (meta_edit("policy", _shape), "and its file holds"),
    "huge_shape": (huge_shape, "and its file holds"),
    "schema_kind_path": (schema_edit("policy", {"kind": "path", "value": "/etc/passwd"}), "of kind 'path'"),
    "schema_kind_unknown": (schema_edit("policy", {"kind": "pickle", "value": "gASV"}), "of kind 'pickle'"),
    "schema_numpy_object": (schema_edit("policy", {"kind": "numpy_scalar", "dtype": "O", "value": 1}),
                            "numpy dtype 'O'"),
    "zip_bomb": (zip_bomb, "is compressed"),
    "symlink_member": (symlink, "is not a regular file"),
    "duplicate_member": (duplicate, "appears twice"),
    "deep_json": (deep_json(100_000), "nested deeper than 64"),
    "deep_json_within_recursion": (deep_json(80), "nested deeper than 64"),
    "huge_json": (huge_json, "bytes: at most"),
    "absolute_name": (renamed(lambda base: f"/{base}/state.json"), "is not a name vbc-trl writes"),
    "dotdot_name": (renamed(lambda base: f"{base}/../../state.json"), "is not a name vbc-trl writes"),
    "backslash_name": (renamed(lambda base: f"{base}\\state.json"), "is not a name vbc-trl writes"),
    "unicode_name": (renamed(lambda base: f"{base}/stat\u0435.json"), "is not a name vbc-trl writes"),
    "unicode_folder": (renamed(lambda base: base.replace("policy", "pol\u0131cy") + "/state.json"),
                       "is not a name vbc-trl writes"),
    "bidi_name": (renamed(lambda base: f"{base}/state.json\u202e"), "is not a name vbc-trl writes"),
    "unknown_component": (unknown_component, "component 'zz' is not one vbc-trl writes"),
    "other_adapter": (other_adapter, "is written by 'torchrl.dump_load'"),
    "unlisted_member": (unlisted_member, "belongs to no component"),
}


def crafted(case: str, checkpoint: Path, folder_: Path, canary: Path) -> tuple[Path, str]:
    make, words = CRAFTS[case]
    return make(checkpoint, folder_ / f"{case}.ckpt", canary), words
