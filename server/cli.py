"""Command-line entry point (grows with the issues)."""


def main() -> None:
    print("pa10-servo")
