"""Perturbation generators (how to attack) and attack policies (when and what to attack).

Imports robustdrive, never defenses. Filled by the attack issue (FGSM/PGD, the sparse adversary, baselines).
"""
