"""Stage 7, the Zubov learner (`learner`, Section IX): training W_N, guided by the level the
shell form certifies, so above the certificates."""
