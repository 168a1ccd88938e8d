"""Print the package sources pip is configured with as uv options, one per line.

uv reads no pip.conf or PIP_* variables, so tools/bootstrap.sh hands it the
index URLs and find-links pip would use (mirrors and local wheel folders included).
"""
import shlex
import subprocess
import sys

OPTIONS = {"index-url": "--index-url", "extra-index-url": "--extra-index-url", "find-links": "--find-links"}


def main(python: str) -> None:
    listing = subprocess.run([python, "-m", "pip", "config", "list"], capture_output=True, text=True).stdout
    chosen = {}
    for line in listing.splitlines():
        key, _, value = line.partition("=")
        name = key.rsplit(".", 1)[-1]
        if name in OPTIONS and value:
            # environment entries (":env:.") override the files', as in pip
            if key.startswith(":env:") or name not in chosen:
                chosen[name] = shlex.split(value)[0].split()
    for name, values in chosen.items():
        for value in values:
            print(OPTIONS[name])
            print(value)


if __name__ == "__main__":
    main(sys.argv[1])
