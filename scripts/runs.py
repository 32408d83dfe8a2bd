"""Shared by the report scripts: reads concatenated JSON objects (one per run) from stdin."""
import json
import sys


def read_runs():
    text, docs, i = sys.stdin.read(), [], 0
    dec = json.JSONDecoder()
    while i < len(text):
        while i < len(text) and text[i].isspace():
            i += 1
        if i >= len(text):
            break
        obj, i = dec.raw_decode(text, i)
        docs.append(obj)
    return docs
