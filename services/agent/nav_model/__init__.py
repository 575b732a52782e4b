"""The learned action model for R2R/REVERIE navigation: per step a distribution over the navigable
candidates + STOP and the paper's two extra heads, S (subtask done) and R (will it be completed).

- `text.py`: the text inputs: a learned vocabulary (word ids, the default) or the offline MiniLM
  sentence vectors of subtasks, instructions and object names (cached).
- `align.py`: sub-instruction <-> sub-path alignment for train (FGR2R has it for val_seen only).
- `features.py`: one step (observation, subtask, instruction, own history) -> the network's inputs.
- `network.py`: the PyTorch module (word attention; about 1 M parameters with the full vocabulary).
- `checkpoint.py`: save / load with a version, the vocabulary or the embedding's name and dimension.
- `model.py`: `LearnedActionModel`, the `ActionModel` the agent loop runs.
- `training.py`: the labels of paper section 5.3, teacher forcing, DAgger rollouts (R on the model's
  own moves), the hold-out, the card.
"""
