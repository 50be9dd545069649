"""Model backends, one module per role (parse, llm, t2i, edit, segment, depth, guidance).

Backends take and return plain data, arrays or images and import nothing from the graph;
each module holds a small registry by name.
"""
