"""What a vbc-trl checkpoint archive may hold, checked before any of it is used: the ZIP
entries, the member names, the manifest, and each component's layout, down to the type of
every entry of a state. The standard library only.

The writer (``vbc_trl.rl.checkpoint.save_checkpoint`` through ``torchrl.checkpoint``) writes a
ZIP archive whose members are all stored (not compressed), regular files with plain ASCII
names:

    manifest.json                                    the components, their adapters and files
    vbc_integrity.json                               the SHA-256 and size of every other member
    vbc_signature.json                               with a key only: its HMAC (vbc_trl.store.signing)
    components/NNNN-<name>/value.json                a JSON part (progress, config, env, metrics)
    components/NNNN-<name>/state.json                a state dict's structure (torchrl's schema)
    components/NNNN-<name>/state/meta.json           its tensors' dtypes and shapes (tensordict)
    components/NNNN-<name>/state/tensor_XXXXXXXX.memmap   one tensor's raw bytes

Anything else is refused: another name or component, a compressed, encrypted, linked or
repeated entry, a tensordict entry that is not a plain tensor (a ``NonTensorData`` with its
``other.pickle``, a nested or custom class), a state schema kind that is not plain data, a
tensor whose declared shape does not match its bytes, JSON nested deeper or larger than the
bounds. So tensordict, which would unpickle a non-tensor entry, only ever sees tensors.
"""

from __future__ import annotations

import json
import math
import re
import stat
import zipfile

#: The largest member (a tensor's bytes) and the largest JSON member, in bytes.
MAX_MEMBER_BYTES = 1 << 30
MAX_JSON_BYTES = 64 << 20
#: The most members an archive may hold, and the deepest JSON nesting a member may have.
MAX_MEMBERS = 10_000
MAX_JSON_DEPTH = 64
#: The most dimensions a tensor may declare.
MAX_TENSOR_DIMS = 8

MANIFEST_MEMBER = "manifest.json"
INTEGRITY_MEMBER = "vbc_integrity.json"
SIGNATURE_MEMBER = "vbc_signature.json"
TOP_MEMBERS = (MANIFEST_MEMBER, INTEGRITY_MEMBER, SIGNATURE_MEMBER)

#: The components the writer writes, by the adapter that writes them.
JSON_COMPONENTS = ("progress", "config", "env", "metrics")
STATE_COMPONENTS = ("policy", "value", "optimizer", "scheduler", "rng", "collection")
_ADAPTERS = {"torchrl.json": JSON_COMPONENTS, "torchrl.state_dict": STATE_COMPONENTS}

_COMPONENT_PATH = re.compile(r"components/[0-9]{4}-([a-z_]{1,32})", re.ASCII)
_TENSOR_FILE = re.compile(r"state/(tensor_[0-9]{8})\.memmap", re.ASCII)
_DEVICE = re.compile(r"cpu|cuda(:[0-9]{1,2})?", re.ASCII)
_NUMPY_DTYPE = re.compile(r"[<>|=]?[biuf][1248]", re.ASCII)
#: Bytes per element of the tensor dtypes a state may hold.
TENSOR_DTYPES = {"torch.bool": 1, "torch.uint8": 1, "torch.int8": 1, "torch.int16": 2, "torch.int32": 4,
                 "torch.int64": 8, "torch.float16": 2, "torch.bfloat16": 2, "torch.float32": 4,
                 "torch.float64": 8}
#: What tensordict's ``meta.json`` of a plain ``TensorDict`` of tensors holds besides them.
_META_TOP = {"shape": [], "_type": "<class 'tensordict._td.TensorDict'>", "_format_version": 1,
             "_class": "tensordict:TensorDict"}
_MANIFEST_KEYS = {"checkpoint_id", "components", "container", "created_at", "format", "format_version",
                  "metadata", "versions"}


class LayoutError(ValueError):
    """An archive that holds something the writer does not write; the message says what."""


def check_entries(archive: zipfile.ZipFile, file_size: int) -> list[str]:
    """The member names of ``archive`` (a file of ``file_size`` bytes), each entry checked
    from the ZIP directory alone, before any member is read: an allowed name, not repeated,
    stored uncompressed and unencrypted, a regular file, at most ``MAX_MEMBER_BYTES`` (a
    JSON member ``MAX_JSON_BYTES``); all of them fitting in the file (no entries sharing
    their bytes)."""
    infos = archive.infolist()
    if len(infos) > MAX_MEMBERS:
        raise LayoutError(f"it has {len(infos)} members: at most {MAX_MEMBERS} are allowed")
    seen: set[str] = set()
    stored = 0
    for info in infos:
        name = info.filename
        if name in seen:
            raise LayoutError(f"member {name!r} appears twice")
        seen.add(name)
        if not allowed_name(name):
            raise LayoutError(f"member {name!r} is not a name vbc-trl writes (a component file under "
                              "components/NNNN-<name>/, or one of " + ", ".join(TOP_MEMBERS) + ")")
        kind = stat.S_IFMT(info.external_attr >> 16)
        if kind not in (0, stat.S_IFREG):
            raise LayoutError(f"member {name!r} is not a regular file (a link or a folder entry)")
        if info.flag_bits & 0x1:
            raise LayoutError(f"member {name!r} is encrypted")
        if info.compress_type != zipfile.ZIP_STORED or info.compress_size != info.file_size:
            raise LayoutError(f"member {name!r} is compressed: vbc-trl stores members uncompressed")
        limit = MAX_JSON_BYTES if name.endswith(".json") else MAX_MEMBER_BYTES
        if info.file_size > limit:
            raise LayoutError(f"member {name!r} declares {info.file_size} bytes: at most {limit} are allowed")
        stored += info.file_size
    if stored > file_size:
        raise LayoutError(f"its members declare {stored} bytes in a file of {file_size} (entries overlap)")
    return [info.filename for info in infos]


def allowed_name(name: str) -> bool:
    """Whether ``name`` is a member name the writer writes (``TOP_MEMBERS`` or a component
    file), in plain ASCII with no other folder."""
    if name in TOP_MEMBERS:
        return True
    folder, _, file = _split(name)
    return bool(folder) and (file in ("value.json", "state.json", "state/meta.json")
                             or _TENSOR_FILE.fullmatch(file) is not None)


def _split(name: str) -> tuple[str, str, str]:
    """``(component folder, "/", file inside it)`` of a component member, or empty strings."""
    match = _COMPONENT_PATH.match(name)
    if match is None or name[match.end():match.end() + 1] != "/":
        return "", "", ""
    return match.group(0), "/", name[match.end() + 1:]


def load_json(data: bytes, what: str) -> object:
    """``data`` as JSON, at most ``MAX_JSON_BYTES`` and nested at most ``MAX_JSON_DEPTH``
    deep; ``LayoutError`` naming ``what`` otherwise."""
    if len(data) > MAX_JSON_BYTES:
        raise LayoutError(f"{what} has {len(data)} bytes: at most {MAX_JSON_BYTES} are allowed")
    try:
        value = json.loads(data)
    except RecursionError:  # nested deeper than the interpreter's recursion limit
        raise LayoutError(f"{what} is nested deeper than {MAX_JSON_DEPTH} levels") from None
    except (UnicodeDecodeError, ValueError) as err:
        raise LayoutError(f"{what} is not JSON ({type(err).__name__}: {' '.join(str(err).split())[:120]})") from None
    if json_depth(value) > MAX_JSON_DEPTH:
        raise LayoutError(f"{what} is nested deeper than {MAX_JSON_DEPTH} levels")
    return value


def json_depth(value: object) -> int:
    """How deep lists and mappings nest in ``value`` (a scalar: 0), without recursion."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        node, depth = stack.pop()
        children = node.values() if isinstance(node, dict) else node if isinstance(node, list) else None
        if children is None:
            continue
        deepest = max(deepest, depth)
        stack.extend((child, depth + 1) for child in children)
    return deepest


def check_manifest(manifest: object, names: set[str]) -> dict:
    """The manifest's components, checked: known names, each with the adapter and the files
    that write it, in its own folder; and the archive's members exactly those files and the
    top members (``names``)."""
    if not isinstance(manifest, dict) or set(manifest) - _MANIFEST_KEYS:
        extra = sorted(set(manifest) - _MANIFEST_KEYS) if isinstance(manifest, dict) else manifest
        raise LayoutError(f"its manifest is not torchrl's (unknown entries {extra})")
    if (manifest.get("format"), manifest.get("format_version"), manifest.get("container")) != \
            ("torchrl.checkpoint", 1, "archive"):
        raise LayoutError("its manifest is not of a torchrl.checkpoint archive, format version 1")
    components = manifest.get("components")
    if not isinstance(components, dict):
        raise LayoutError("its manifest lists no components")
    expected, folders = set(), set()
    for name, record in components.items():
        files = _component_files(name, record)
        if record["path"] in folders:
            raise LayoutError(f"the {name} component's folder {record['path']!r} is another component's too")
        folders.add(record["path"])
        missing = sorted(files - names)
        if missing:
            raise LayoutError(f"member {missing[0]} of the {name} component is missing")
        expected |= files
    unlisted = sorted(names - expected - set(TOP_MEMBERS))
    if unlisted:
        raise LayoutError(f"member {unlisted[0]!r} belongs to no component of its manifest")
    return components


def _component_files(name: str, record: object) -> set[str]:
    """The members of the component ``name`` its manifest entry ``record`` lists, checked: a
    component vbc-trl writes, with the adapter that writes it, in its own folder, with the
    files that adapter writes."""
    adapter = next((a for a, known in _ADAPTERS.items() if name in known), None)
    if adapter is None:
        raise LayoutError(f"component {name!r} is not one vbc-trl writes ({', '.join(JSON_COMPONENTS + STATE_COMPONENTS)})")
    if not isinstance(record, dict) or set(record) != {"adapter", "adapter_version", "files", "path"}:
        raise LayoutError(f"the {name} component's manifest entry is malformed")
    if (record["adapter"], record["adapter_version"]) != (adapter, 1):
        raise LayoutError(f"the {name} component is written by {record['adapter']!r}: {adapter} version 1 writes it")
    folder = _COMPONENT_PATH.fullmatch(record["path"]) if isinstance(record["path"], str) else None
    if folder is None or folder.group(1) != name:
        raise LayoutError(f"the {name} component's folder {record['path']!r} is not components/NNNN-{name}")
    files = record["files"]
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files) or len(set(files)) != len(files):
        raise LayoutError(f"the {name} component's file list is malformed")
    if adapter == "torchrl.json":
        wanted, described = {"value.json"}, "value.json"
    else:
        wanted = {"state.json", "state/meta.json"} | {f for f in files if _TENSOR_FILE.fullmatch(f)}
        described = "state.json, state/meta.json and state/tensor_XXXXXXXX.memmap files"
    if set(files) != wanted:
        raise LayoutError(f"the {name} component lists {sorted(files)}: {adapter} writes {described}")
    return {f"{record['path']}/{f}" for f in files}


def check_state(name: str, meta: object, schema: object, sizes: dict[str, int]) -> None:
    """A state component ``name``: its ``meta.json`` (``meta``) a plain ``TensorDict`` of
    tensors of allowed dtypes, each tensor file's size (``sizes``: by tensor key, absent for
    a file not written) what its declared shape takes, and its ``state.json`` (``schema``)
    plain data referring to those tensors only."""
    where = f"the {name} component's state"
    if not isinstance(meta, dict):
        raise LayoutError(f"{where}/meta.json is not a mapping")
    for key, value in _META_TOP.items():
        if meta.get(key) != value:
            raise LayoutError(f"{where}/meta.json has {key}={meta.get(key)!r}: a plain TensorDict has {value!r}")
    if meta.get("device") is not None and not _is_device(meta.get("device")):
        raise LayoutError(f"{where}/meta.json has device={meta.get('device')!r}")
    tensors = {k: v for k, v in meta.items() if k not in _META_TOP and k != "device"}
    for key, entry in tensors.items():
        _check_tensor(where, key, entry, sizes.get(key))
    for key in set(sizes) - set(tensors):
        raise LayoutError(f"{where} has the file of {key}, which its meta.json does not declare")
    _check_schema(where, schema, set(tensors))


def _is_device(value: object) -> bool:
    return isinstance(value, str) and _DEVICE.fullmatch(value) is not None


def _check_tensor(where: str, key: str, entry: object, size: int | None) -> None:
    if re.fullmatch(r"tensor_[0-9]{8}", key, re.ASCII) is None:
        raise LayoutError(f"{where} has an entry {key!r} that is not a tensor (tensordict would read it "
                          "as another type, a pickle among them)")
    if not isinstance(entry, dict) or set(entry) != {"device", "shape", "dtype", "is_nested"}:
        raise LayoutError(f"{where} entry {key} is not a plain tensor's (device, shape, dtype, is_nested)")
    if entry["is_nested"] is not False or not _is_device(entry["device"]):
        raise LayoutError(f"{where} entry {key} is nested or on device {entry['device']!r}")
    itemsize = TENSOR_DTYPES.get(entry["dtype"])
    if itemsize is None:
        raise LayoutError(f"{where} entry {key} has dtype {entry['dtype']!r}: allowed are "
                          + ", ".join(TENSOR_DTYPES))
    shape = entry["shape"]
    if not (isinstance(shape, list) and len(shape) <= MAX_TENSOR_DIMS
            and all(isinstance(d, int) and not isinstance(d, bool) and 0 <= d <= MAX_MEMBER_BYTES for d in shape)):
        raise LayoutError(f"{where} entry {key} declares the shape {shape!r}: at most {MAX_TENSOR_DIMS} "
                          f"dimensions of 0 to {MAX_MEMBER_BYTES}")
    needed = math.prod(shape) * itemsize
    if needed != (size or 0):
        raise LayoutError(f"{where} entry {key} declares the shape {shape} of {entry['dtype']} "
                          f"({needed} bytes), and its file holds {size or 0}")


#: torchrl's state-dict schema kinds that are plain data, with the entries each holds.
_KINDS = {"tensor": {"kind", "key", "device"}, "numpy": {"kind", "key", "dtype"}, "dict": {"kind", "items"},
          "ordered_dict": {"kind", "items", "metadata"}, "list": {"kind", "items"}, "tuple": {"kind", "items"},
          "torch_size": {"kind", "items"}, "value": {"kind", "value"},
          "numpy_scalar": {"kind", "dtype", "value"}}


def _check_schema(where: str, schema: object, tensors: set[str]) -> None:
    """Every node of a ``state.json`` a plain-data kind of ``_KINDS``, well formed, its
    tensors among ``tensors``; without recursion."""
    stack = [schema]
    while stack:
        node = stack.pop()
        kind = node.get("kind") if isinstance(node, dict) else None
        if kind not in _KINDS or not set(node) <= _KINDS[kind] or not {"kind"} | (_KINDS[kind] - {"metadata"}) <= set(node):
            raise LayoutError(f"{where}.json has an entry of kind {kind!r}: allowed are {', '.join(_KINDS)}, "
                              "each with its fields")
        if kind in ("tensor", "numpy") and node["key"] not in tensors:
            raise LayoutError(f"{where}.json refers to the tensor {node['key']!r}, which its meta.json lacks")
        if kind == "tensor" and not _is_device(node["device"]):
            raise LayoutError(f"{where}.json puts a tensor on device {node['device']!r}")
        if kind in ("numpy", "numpy_scalar") and not (isinstance(node["dtype"], str)
                                                      and _NUMPY_DTYPE.fullmatch(node["dtype"])):
            raise LayoutError(f"{where}.json has the numpy dtype {node['dtype']!r}: a number type is allowed")
        if kind in ("value", "numpy_scalar") and not _is_scalar(node["value"]):
            raise LayoutError(f"{where}.json holds a value that is not a JSON number, string or null")
        items = node.get("items")
        if kind == "torch_size":
            if not (isinstance(items, list) and all(isinstance(i, int) and not isinstance(i, bool) for i in items)):
                raise LayoutError(f"{where}.json has a malformed torch_size")
        elif kind in ("dict", "ordered_dict"):
            if not (isinstance(items, list) and all(isinstance(i, list) and len(i) == 2 for i in items)):
                raise LayoutError(f"{where}.json has a mapping whose items are not pairs")
            stack.extend(part for pair in items for part in pair)
            if node.get("metadata") is not None:
                stack.append(node["metadata"])
        elif kind in ("list", "tuple"):
            if not isinstance(items, list):
                raise LayoutError(f"{where}.json has a {kind} without items")
            stack.extend(items)


def _is_scalar(value: object) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))
