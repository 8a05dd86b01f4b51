"""The check of an exported folder's files before anything is made of them: every path
``controller.json`` names lies inside the folder, and the ONNX policy is the kind of model the
exporter writes (``vbc_trl.rl.policy_export``: a multilayer perceptron, one ``observation``
input and one ``action`` output, affine layers and sigmoid or tanh activations of the
standard ONNX domain, its weights inside the file), checked with ``onnx`` before onnxruntime
makes a session of it. So a shared export cannot make the controller read a file elsewhere
(an absolute or ``../`` path, a link out of the folder, ONNX external data) or run an
operator beyond those (a custom domain's, a subgraph's).
"""

from __future__ import annotations

from pathlib import Path

#: The operators the exporter writes for the policy networks: affine layers (``Gemm``, or
#: ``MatMul`` and ``Add``) and the activations (``Sigmoid``: DSPG's; ``Tanh``: the others').
EXPORTED_OPS = ("Gemm", "MatMul", "Add", "Sigmoid", "Tanh")
#: The largest ONNX file read (the policies are some kilobytes).
MAX_MODEL_BYTES = 64 << 20
_STANDARD_DOMAINS = ("", "ai.onnx")


def inside(folder: str | Path, name: object, what: str) -> Path:
    """The file ``name`` (a relative path string from ``controller.json``) of the export
    ``folder``, refused unless it resolves, links followed, to a file inside the folder."""
    root = Path(folder).resolve()
    if not isinstance(name, str) or not name or "\0" in name:
        raise ValueError(f"{what}={name!r} is not allowed: must be the name of a file in {str(folder)!r}")
    path = (root / name).resolve()
    if Path(name).is_absolute() or not path.is_relative_to(root):
        raise ValueError(f"{what}={name!r} is not allowed: it points outside the export folder {str(folder)!r}")
    return path


def check_model(path: str | Path) -> None:
    """Refuse, naming ``path``, an ONNX file that is not what the exporter writes (see the
    module docstring): too large or unreadable, with external data, functions, another
    domain's or another operator, or other inputs and outputs."""
    import onnx

    path = Path(path)
    where = f"ONNX policy {str(path)!r}"
    if not path.is_file():
        raise ValueError(f"{where} is not a file")
    size = path.stat().st_size
    if size > MAX_MODEL_BYTES:
        raise ValueError(f"{where} has {size} bytes: at most {MAX_MODEL_BYTES} are allowed")
    try:
        model = onnx.load_model_from_string(path.read_bytes())
    except Exception as err:  # protobuf's DecodeError and the like: a file that is not a model
        raise ValueError(f"{where} is not a readable ONNX model ({type(err).__name__})") from None
    graph = model.graph
    domains = {opset.domain for opset in model.opset_import}
    if not domains <= set(_STANDARD_DOMAINS) or len(model.functions):
        raise ValueError(f"{where} uses operator domains {sorted(domains)} or functions: the exporter "
                         "writes the standard domain only")
    for node in graph.node:
        if node.domain not in _STANDARD_DOMAINS or node.op_type not in EXPORTED_OPS:
            raise ValueError(f"{where} has the operator {node.domain or 'ai.onnx'}.{node.op_type}: allowed are "
                             f"{', '.join(EXPORTED_OPS)} (what vbc-export writes)")
        if any(a.type in (onnx.AttributeProto.GRAPH, onnx.AttributeProto.GRAPHS) for a in node.attribute):
            raise ValueError(f"{where} has a subgraph in {node.op_type}")
    tensors = [*graph.initializer, *(s.values for s in graph.sparse_initializer)]
    if any(t.data_location == onnx.TensorProto.EXTERNAL or len(t.external_data) for t in tensors):
        raise ValueError(f"{where} keeps weights in external data: the exporter writes them into the file")
    names = ([i.name for i in graph.input if i.name not in {t.name for t in graph.initializer}],
             [o.name for o in graph.output])
    if names != (["observation"], ["action"]):
        raise ValueError(f"{where} has inputs {names[0]} and outputs {names[1]}: the exporter writes one "
                         "input 'observation' and one output 'action'")
