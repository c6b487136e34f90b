# bad: a mistyped kind
kind: virtual_wal
name: wall-typo
