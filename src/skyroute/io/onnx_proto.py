"""A minimal writer of ONNX model bytes (protobuf wire format), so no `onnx` import is needed.

`import onnx` costs about 1.6 s, more than half of `skyroute plan`'s budget, and all the
runtime needs is to *write* a few small graphs, which takes varints and length-delimited
fields only. The field numbers are those of `onnx.proto3` (ModelProto, GraphProto,
NodeProto, AttributeProto, TensorProto, ValueInfoProto, TypeProto, TensorShapeProto).
Only what skyroute's graphs (the segmentation network's, `perception.onnx_runtime`, and
the inpainter's, `occlusion.pconv_onnx`) use is covered: float32 and int64 tensors
(raw_data), int, ints, float and string attributes, and tensor types with fixed or
symbolic dims. `Graph` collects the nodes and initializers of one graph as it is built.

A model is mostly its weights (11 MB for the shipped networks), so the messages that hold
them are not built by concatenation, which copied every byte once per nesting level, a
dozen times: `tensor` and `model` write each length prefix ahead of its message and join
the pieces once (0.13 s a network before, 0.05 s now, in a fresh process).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Sequence

import numpy as np

IR_VERSION = 8
OPSET = 17

# TensorProto.DataType
FLOAT = 1
INT64 = 7
_DTYPES = {np.dtype(np.float32): FLOAT, np.dtype(np.int64): INT64}

# AttributeProto.AttributeType
_ATTR_FLOAT, _ATTR_INT, _ATTR_STRING, _ATTR_INTS = 1, 2, 3, 7


def varint(value: int) -> bytes:
    """Base-128 varint of an int64 (negative numbers as their 64-bit two's complement).

    Examples
    --------
    >>> varint(1), varint(300), len(varint(-1))
    (b'\\x01', b'\\xac\\x02', 10)
    """
    v = int(value) & ((1 << 64) - 1)
    out = bytearray()
    while True:
        byte = v & 0x7F
        v >>= 7
        if v:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _key(field: int, wire: int) -> bytes:
    return varint((field << 3) | wire)


def f_int(field: int, value: int) -> bytes:
    """A varint field (wire type 0)."""
    return _key(field, 0) + varint(value)


def _prefix(field: int, size: int) -> bytes:
    """The key and length of a length-delimited field of `size` bytes, its data to follow."""
    return _key(field, 2) + varint(size)


def f_bytes(field: int, value: bytes | str) -> bytes:
    """A length-delimited field (wire type 2): bytes, a string or an embedded message."""
    data = value.encode() if isinstance(value, str) else bytes(value)
    return _prefix(field, len(data)) + data


def _fields(field: int, messages: Iterable[bytes]) -> list[bytes]:
    """Pieces of a repeated length-delimited field: each message after its prefix."""
    out: list[bytes] = []
    for m in messages:
        out += [_prefix(field, memoryview(m).nbytes), m]
    return out


def f_float(field: int, value: float) -> bytes:
    """A float field (wire type 5, little-endian fixed32)."""
    return _key(field, 5) + struct.pack("<f", value)


def f_packed_ints(field: int, values: Iterable[int]) -> bytes:
    """A packed repeated int64 field (proto3's default encoding)."""
    return f_bytes(field, b"".join(varint(v) for v in values))


def tensor(name: str, array: np.ndarray) -> bytes:
    """TensorProto bytes of a float32 or int64 array (dims, data_type, name, raw_data)."""
    a = np.asarray(array)
    if a.dtype not in _DTYPES:
        raise TypeError(f"tensor {name!r}: unsupported dtype {a.dtype}")
    raw = memoryview(np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<")).reshape(-1))
    raw = raw.cast("B")
    head = f_packed_ints(1, a.shape) + f_int(2, _DTYPES[a.dtype]) + f_bytes(8, name)
    return b"".join([head, _prefix(9, raw.nbytes), raw])


def attribute(name: str, value: int | float | str | Sequence[int]) -> bytes:
    """AttributeProto bytes; the type follows the Python value (bool and int: INT)."""
    head = f_bytes(1, name)
    if isinstance(value, bool | int | np.integer):
        return head + f_int(3, int(value)) + f_int(20, _ATTR_INT)
    if isinstance(value, float):
        return head + f_float(2, value) + f_int(20, _ATTR_FLOAT)
    if isinstance(value, str):
        return head + f_bytes(4, value) + f_int(20, _ATTR_STRING)
    return head + f_packed_ints(8, value) + f_int(20, _ATTR_INTS)


def node(op_type: str, inputs: Sequence[str], outputs: Sequence[str], name: str = "",
         **attrs: int | float | str | Sequence[int]) -> bytes:
    """NodeProto bytes (default domain); `""` in `inputs` is an omitted optional input."""
    out = b"".join(f_bytes(1, i) for i in inputs) + b"".join(f_bytes(2, o) for o in outputs)
    if name:
        out += f_bytes(3, name)
    out += f_bytes(4, op_type)
    return out + b"".join(f_bytes(5, attribute(k, v)) for k, v in attrs.items())


def value_info(name: str, shape: Sequence[int | str], elem_type: int = FLOAT) -> bytes:
    """ValueInfoProto bytes of a tensor: each dim a size (int) or a symbolic name (str)."""
    dims = b"".join(f_bytes(1, f_int(1, d) if isinstance(d, int) else f_bytes(2, d))
                    for d in shape)
    tensor_type = f_int(1, elem_type) + f_bytes(2, dims)
    return f_bytes(1, name) + f_bytes(2, f_bytes(1, tensor_type))


def model(nodes: Sequence[bytes], name: str, inputs: Sequence[bytes],
          outputs: Sequence[bytes], initializers: Sequence[bytes] = (),
          producer: str = "skyroute") -> bytes:
    """ModelProto bytes of one graph (ir_version `IR_VERSION`, default-domain `OPSET`).

    Examples
    --------
    A graph that adds one to its input, run by ONNX Runtime:

    >>> import onnxruntime as ort
    >>> one = tensor("one", np.ones((1,), np.float32))
    >>> b = model([node("Add", ["x", "one"], ["y"])], "add1", [value_info("x", ["n"])],
    ...           [value_info("y", ["n"])], [one])
    >>> s = ort.InferenceSession(b, providers=["CPUExecutionProvider"])
    >>> s.run(None, {"x": np.arange(3, dtype=np.float32)})[0].tolist()
    [1.0, 2.0, 3.0]
    """
    graph = [*_fields(1, nodes), f_bytes(2, name), *_fields(5, initializers),
             *_fields(11, inputs), *_fields(12, outputs)]
    opset = f_bytes(1, "") + f_int(2, OPSET)
    head = f_int(1, IR_VERSION) + f_bytes(2, producer)
    size = sum(memoryview(m).nbytes for m in graph)
    return b"".join([head, _prefix(7, size), *graph, f_bytes(8, opset)])


class Graph:
    """The nodes and initializers of one graph being built; `model` writes its bytes.

    Examples
    --------
    >>> g = Graph()
    >>> y = g.op("Add", ["x", g.const("one", np.ones((1,), np.float32))], "y")
    >>> len(g.nodes), len(g.inits), y
    (1, 1, 'y')
    """

    def __init__(self) -> None:
        self.nodes: list[bytes] = []
        self.inits: list[bytes] = []
        self._names: set[str] = set()
        self._count = 0

    def const(self, name: str, array: np.ndarray) -> str:
        """An initializer named `name` (added once; a second call returns the name)."""
        if name not in self._names:
            self._names.add(name)
            self.inits.append(tensor(name, array))
        return name

    def op(self, op_type: str, inputs: list[str], out: str | None = None, **attrs) -> str:
        """A node; its output is `out`, or a fresh name; returns the output's name."""
        self._count += 1
        out = out or f"{op_type.lower()}_{self._count}"
        self.nodes.append(node(op_type, inputs, [out], f"n{self._count}", **attrs))
        return out

    def conv(self, x: str, weight: np.ndarray, bias: np.ndarray | None, name: str,
             stride: int = 1, dilation: int = 1, out: str | None = None,
             pads: tuple[int, int] | None = None, group: int = 1) -> str:
        """A square convolution (weights cast to float32; no bias with None), padding
        `dilation * (k // 2)` on every side, or `pads` (before, after) on both axes."""
        k = weight.shape[-1]
        lo, hi = pads if pads is not None else (dilation * (k // 2),) * 2
        inputs = [x, self.const(f"{name}.w", np.asarray(weight).astype(np.float32))]
        if bias is not None:
            inputs.append(self.const(f"{name}.b", np.asarray(bias).astype(np.float32)))
        return self.op("Conv", inputs, out, kernel_shape=[k, k], pads=[lo, lo, hi, hi],
                       strides=[stride, stride], dilations=[dilation, dilation], group=group)

    def model(self, name: str, inputs: list[bytes], outputs: list[bytes]) -> bytes:
        """The ModelProto bytes of the graph (`model`)."""
        return model(self.nodes, name, inputs, outputs, self.inits)
