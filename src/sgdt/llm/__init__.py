"""The LLM side of the planner: a llama.cpp backend, prompt rendering, tolerant parsing of
the model's text, and the grammars that constrain decoding."""
