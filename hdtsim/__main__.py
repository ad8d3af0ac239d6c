"""`python -m hdtsim` is the `hdtsim` command."""
from hdtsim.campaign.cli import main

if __name__ == "__main__":
    main()
