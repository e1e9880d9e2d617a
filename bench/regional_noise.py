"""``python -m bench.front_end_option --option regional_noise`` under its earlier name."""

from bench.front_end_option import main

if __name__ == "__main__":
    main(option="regional_noise")
