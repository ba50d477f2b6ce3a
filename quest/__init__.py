"""Watson-Pelli QUEST for Yes/No detection (log10 intensity), with Psychtoolbox semantics."""
