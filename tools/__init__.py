"""Developer tools that are not part of the installed package (``tools.arm64_root``: a Debian
arm64 root under qemu-user for the Raspberry Pi deploy test and benchmark)."""
