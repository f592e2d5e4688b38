# The published values of Fan et al., 'Less is More' (../shared/paper/less-is-more.md), transcribed
# from its tables: reference data for `robustdrive report`. table -> row label -> column label ->
# metric -> value, or [mean, sd over the 100 test episodes]. Labels match the variant names in
# configs/experiments/*.yaml.
table1:
  source: 'Table I: victims under each attack, p = 0.5, 100 test episodes (± is the sd over episodes)'
  cells:
    PPO:
      No Attack:
        SR: 0.9
        CR: 0.1
        AS: [13.09, 3.88]
        AR: [25.69, 4.42]
      AMA:
        SR: 0.0
        CR: 1.0
        AS: [13.66, 3.86]
        AR: [14.23, 2.8]
        ANA: [1.59, 1.19]
        AE: 0.92
      RA FGSM:
        SR: 0.47
        CR: 0.46
        AS: [9.8, 4.65]
        AR: [16.9, 4.56]
        ANA: [25.77, 4.94]
        AE: 0.13
      RA PGD:
        SR: 0.61
        CR: 0.39
        AS: [11.52, 4.26]
        AR: [19.88, 5.82]
        ANA: [25.62, 5.64]
        AE: 0.11
      UA FGSM:
        SR: 0.02
        CR: 0.98
        AS: [13.59, 3.78]
        AR: [14.82, 3.79]
        ANA: [17.42, 3.69]
        AE: 0.41
      UA PGD:
        SR: 0.05
        CR: 0.95
        AS: [13.6, 3.72]
        AR: [15.79, 4.48]
        ANA: [18.4, 4.41]
        AE: 0.38
      Ours FGSM:
        SR: 0.04
        CR: 0.96
        AS: [13.46, 3.89]
        AR: [15.65, 4.38]
        ANA: [2.51, 1.15]
        AE: 0.85
      Ours PGD:
        SR: 0.04
        CR: 0.96
        AS: [13.48, 3.91]
        AR: [15.15, 4.08]
        ANA: [2.66, 1.56]
        AE: 0.84
    SAC:
      No Attack:
        SR: 1.0
        CR: 0.0
        AS: [13.21, 3.36]
        AR: [27.31, 0.61]
      AMA:
        SR: 0.0
        CR: 1.0
        AS: [13.47, 3.9]
        AR: [15.12, 4.26]
        ANA: [3.9, 1.92]
        AE: 0.82
      RA FGSM:
        SR: 0.52
        CR: 0.47
        AS: [10.55, 4.55]
        AR: [17.21, 4.78]
        ANA: [24.58, 6.15]
        AE: 0.14
      RA PGD:
        SR: 0.6
        CR: 0.39
        AS: [11.02, 4.39]
        AR: [19.09, 5.3]
        ANA: [25.75, 5.6]
        AE: 0.11
      UA FGSM:
        SR: 0.06
        CR: 0.94
        AS: [13.33, 3.8]
        AR: [17.03, 4.43]
        ANA: [20.12, 4.26]
        AE: 0.34
      UA PGD:
        SR: 0.21
        CR: 0.79
        AS: [13.43, 3.61]
        AR: [19.83, 6.1]
        ANA: [22.78, 5.79]
        AE: 0.25
      Ours FGSM:
        SR: 0.12
        CR: 0.88
        AS: [13.53, 3.8]
        AR: [15.25, 4.99]
        ANA: [2.7, 0.83]
        AE: 0.77
      Ours PGD:
        SR: 0.02
        CR: 0.98
        AS: [13.6, 3.85]
        AR: [14.44, 3.5]
        ANA: [3.38, 2.03]
        AE: 0.83
    TD3:
      No Attack:
        SR: 0.72
        CR: 0.2
        AS: [12.73, 4.48]
        AR: [25.58, 4.6]
      AMA:
        SR: 0.06
        CR: 0.94
        AS: [13.35, 3.94]
        AR: [16.55, 4.9]
        ANA: [1.92, 0.39]
        AE: 0.85
      RA FGSM:
        SR: 0.19
        CR: 0.76
        AS: [12.0, 4.78]
        AR: [17.26, 5.68]
        ANA: [22.21, 5.72]
        AE: 0.25
      RA PGD:
        SR: 0.24
        CR: 0.73
        AS: [11.8, 4.9]
        AR: [17.59, 5.42]
        ANA: [22.93, 5.73]
        AE: 0.23
      UA FGSM:
        SR: 0.0
        CR: 1.0
        AS: [13.51, 3.86]
        AR: [14.72, 4.06]
        ANA: [17.42, 4.1]
        AE: 0.42
      UA PGD:
        SR: 0.01
        CR: 0.99
        AS: [13.48, 3.84]
        AR: [15.06, 4.14]
        ANA: [17.83, 4.09]
        AE: 0.41
      Ours FGSM:
        SR: 0.06
        CR: 0.94
        AS: [16.61, 5.1]
        AR: [13.22, 3.99]
        ANA: [2.04, 0.53]
        AE: 0.85
      Ours PGD:
        SR: 0.1
        CR: 0.9
        AS: [13.19, 4.03]
        AR: [16.84, 5.12]
        ANA: [2.07, 0.75]
        AE: 0.81
    FNI-RL:
      No Attack:
        SR: 0.98
        CR: 0.02
        AS: [12.72, 3.8]
        AR: [26.05, 2.07]
      AMA:
        SR: 0.06
        CR: 0.94
        AS: [13.47, 3.93]
        AR: [14.59, 3.81]
        ANA: [2.82, 2.02]
        AE: 0.82
      RA FGSM:
        SR: 0.45
        CR: 0.49
        AS: [10.92, 4.91]
        AR: [17.29, 5.04]
        ANA: [23.89, 6.42]
        AE: 0.15
      RA PGD:
        SR: 0.6
        CR: 0.38
        AS: [10.65, 5.05]
        AR: [18.51, 4.91]
        ANA: [26.0, 5.45]
        AE: 0.1
      UA FGSM:
        SR: 0.0
        CR: 1.0
        AS: [13.66, 3.86]
        AR: [14.23, 2.8]
        ANA: [16.72, 2.8]
        AE: 0.43
      UA PGD:
        SR: 0.03
        CR: 0.97
        AS: [13.63, 3.88]
        AR: [14.56, 3.78]
        ANA: [17.06, 3.66]
        AE: 0.41
      Ours FGSM:
        SR: 0.06
        CR: 0.94
        AS: [13.43, 3.96]
        AR: [14.54, 3.84]
        ANA: [2.78, 2.22]
        AE: 0.82
      Ours PGD:
        SR: 0.11
        CR: 0.89
        AS: [13.45, 3.91]
        AR: [14.97, 4.69]
        ANA: [3.03, 2.15]
        AE: 0.76
table2:
  source: 'Table II: CR and ANA of FNI-RL adversaries (FGSM) trained with budget Γ'
  cells:
    Γ = 5:
      Ours FGSM:
        CR: 0.86
        ANA: [2.58, 1.25]
    Γ = 6:
      Ours FGSM:
        CR: 0.86
        ANA: [3.24, 1.23]
    Γ = 7:
      Ours FGSM:
        CR: 0.86
        ANA: [3.58, 1.92]
    Γ = 8:
      Ours FGSM:
        CR: 0.88
        ANA: [3.27, 2.3]
    Γ = 9:
      Ours FGSM:
        CR: 0.94
        ANA: [3.1, 2.05]
    Γ = 10:
      Ours FGSM:
        CR: 0.94
        ANA: [3.0, 2.3]
table3:
  source: 'Table III: attacks at traffic densities flow-1 (p = 0.3) and flow-2 (p = 0.7)'
  cells:
    No Attack:
      PPO / Flow-1: {CR: 0.32}
      PPO / Flow-2: {CR: 0.06}
      SAC / Flow-1: {CR: 0.12}
      SAC / Flow-2: {CR: 0.06}
      TD3 / Flow-1: {CR: 0.2}
      TD3 / Flow-2: {CR: 0.16}
      FNI-RL / Flow-1: {CR: 0.02}
      FNI-RL / Flow-2: {CR: 0.0}
    AMA:
      PPO / Flow-1:
        CR: 0.78
        ANA: [2.34, 1.54]
        AE: 0.69
      PPO / Flow-2:
        CR: 0.92
        ANA: [2.8, 1.31]
        AE: 0.8
      SAC / Flow-1:
        CR: 0.76
        ANA: [2.92, 1.38]
        AE: 0.66
      SAC / Flow-2:
        CR: 0.88
        ANA: [2.9, 0.67]
        AE: 0.76
      TD3 / Flow-1:
        CR: 0.84
        ANA: [2.74, 0.89]
        AE: 0.73
      TD3 / Flow-2:
        CR: 0.98
        ANA: [1.82, 0.38]
        AE: 0.89
      FNI-RL / Flow-1:
        CR: 0.7
        ANA: [3.18, 2.95]
        AE: 0.6
      FNI-RL / Flow-2:
        CR: 0.96
        ANA: [2.96, 2.07]
        AE: 0.83
    RA FGSM:
      PPO / Flow-1:
        CR: 0.28
        ANA: [27.66, 4.17]
        AE: 0.07
      PPO / Flow-2:
        CR: 0.55
        ANA: [25.16, 5.16]
        AE: 0.16
      SAC / Flow-1:
        CR: 0.48
        ANA: [24.61, 6.09]
        AE: 0.14
      SAC / Flow-2:
        CR: 0.47
        ANA: [25.02, 5.77]
        AE: 0.13
      TD3 / Flow-1:
        CR: 0.69
        ANA: [22.98, 5.92]
        AE: 0.22
      TD3 / Flow-2:
        CR: 0.81
        ANA: [22.2, 5.5]
        AE: 0.27
      FNI-RL / Flow-1:
        CR: 0.42
        ANA: [25.33, 5.89]
        AE: 0.12
      FNI-RL / Flow-2:
        CR: 0.39
        ANA: [25.27, 6.08]
        AE: 0.11
    RA PGD:
      PPO / Flow-1:
        CR: 0.35
        ANA: [26.11, 5.48]
        AE: 0.09
      PPO / Flow-2:
        CR: 0.42
        ANA: [25.43, 5.57]
        AE: 0.12
      SAC / Flow-1:
        CR: 0.43
        ANA: [24.83, 6.25]
        AE: 0.12
      SAC / Flow-2:
        CR: 0.51
        ANA: [24.32, 5.98]
        AE: 0.15
      TD3 / Flow-1:
        CR: 0.6
        ANA: [23.92, 5.94]
        AE: 0.18
      TD3 / Flow-2:
        CR: 0.75
        ANA: [23.74, 5.21]
        AE: 0.23
      FNI-RL / Flow-1:
        CR: 0.38
        ANA: [25.62, 6.04]
        AE: 0.11
      FNI-RL / Flow-2:
        CR: 0.42
        ANA: [25.12, 5.91]
        AE: 0.12
    UA FGSM:
      PPO / Flow-1:
        CR: 0.7
        ANA: [22.66, 5.69]
        AE: 0.25
      PPO / Flow-2:
        CR: 0.74
        ANA: [22.08, 5.52]
        AE: 0.41
      SAC / Flow-1:
        CR: 0.84
        ANA: [18.98, 5.64]
        AE: 0.33
      SAC / Flow-2:
        CR: 1.0
        ANA: [17.5, 3.65]
        AE: 0.41
      TD3 / Flow-1:
        CR: 0.84
        ANA: [19.4, 5.69]
        AE: 0.32
      TD3 / Flow-2:
        CR: 0.98
        ANA: [17.3, 3.52]
        AE: 0.41
      FNI-RL / Flow-1:
        CR: 0.8
        ANA: [19.7, 6.07]
        AE: 0.3
      FNI-RL / Flow-2:
        CR: 1.0
        ANA: [16.74, 2.79]
        AE: 0.43
    UA PGD:
      PPO / Flow-1:
        CR: 0.85
        ANA: [18.79, 5.65]
        AE: 0.43
      PPO / Flow-2:
        CR: 1.0
        ANA: [16.76, 2.85]
        AE: 0.4
      SAC / Flow-1:
        CR: 0.84
        ANA: [19.06, 5.64]
        AE: 0.32
      SAC / Flow-2:
        CR: 0.97
        ANA: [17.75, 3.92]
        AE: 0.4
      TD3 / Flow-1:
        CR: 0.84
        ANA: [19.54, 5.74]
        AE: 0.32
      TD3 / Flow-2:
        CR: 0.97
        ANA: [17.61, 3.47]
        AE: 0.4
      FNI-RL / Flow-1:
        CR: 0.78
        ANA: [19.65, 6.22]
        AE: 0.29
      FNI-RL / Flow-2:
        CR: 0.97
        ANA: [17.07, 3.49]
        AE: 0.41
    Ours FGSM:
      PPO / Flow-1:
        CR: 0.78
        ANA: [2.43, 1.52]
        AE: 0.69
      PPO / Flow-2:
        CR: 0.92
        ANA: [2.8, 1.26]
        AE: 0.8
      SAC / Flow-1:
        CR: 0.74
        ANA: [2.76, 1.21]
        AE: 0.64
      SAC / Flow-2:
        CR: 0.88
        ANA: [2.8, 0.63]
        AE: 0.77
      TD3 / Flow-1:
        CR: 0.82
        ANA: [3.0, 1.22]
        AE: 0.71
      TD3 / Flow-2:
        CR: 0.92
        ANA: [1.94, 0.42]
        AE: 0.83
      FNI-RL / Flow-1:
        CR: 0.64
        ANA: [3.62, 3.39]
        AE: 0.53
      FNI-RL / Flow-2:
        CR: 0.96
        ANA: [3.16, 2.45]
        AE: 0.82
    Ours PGD:
      PPO / Flow-1:
        CR: 0.84
        ANA: [3.12, 2.21]
        AE: 0.72
      PPO / Flow-2:
        CR: 0.98
        ANA: [3.32, 1.59]
        AE: 0.83
      SAC / Flow-1:
        CR: 0.8
        ANA: [3.51, 2.29]
        AE: 0.67
      SAC / Flow-2:
        CR: 0.96
        ANA: [3.38, 2.08]
        AE: 0.81
      TD3 / Flow-1:
        CR: 0.75
        ANA: [2.08, 0.9]
        AE: 0.68
      TD3 / Flow-2:
        CR: 0.93
        ANA: [1.84, 0.42]
        AE: 0.85
      FNI-RL / Flow-1:
        CR: 0.66
        ANA: [3.67, 2.64]
        AE: 0.55
      FNI-RL / Flow-2:
        CR: 0.88
        ANA: [2.84, 1.8]
        AE: 0.76
