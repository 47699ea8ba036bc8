"""`python -m spsp_policy.ppo`: train, or continue a run with --resume RUN_DIR (see --help)."""

from spsp_policy.ppo.train import main

if __name__ == "__main__":  # guarded: tools that import every module must not start a run
    main()
