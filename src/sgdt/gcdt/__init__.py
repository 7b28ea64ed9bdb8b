"""The goal-conditioned decision transformer (GCDT).

Offline demonstrations as Minari datasets with the paper's training reward (``dataset``), the
causal transformer over (return-to-go, state, subgoal, action) tokens (``model``), its training
with safetensors checkpoints and resume (``train``), and inference with the paper's
return-to-go rules (``rollout``, Algorithm 2; Section III-B). Builds on ``sgdt.sim``.
"""
