"""Model backends: one file per role (parse, llm, t2i, edit, segment, depth, guidance).

Arrays or images in, arrays or images out; nothing here imports the graph, so a backend
is added in one file. Each role has an offline default and model-backed classes that load
from a local path (safetensors or ``torch.load(weights_only=True)``), plus a registry by
name.
"""
