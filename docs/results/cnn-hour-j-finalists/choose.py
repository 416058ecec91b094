"""Each finalist's mean on the validation courses 0-99 (what `--finalist-episodes 100` plays),
from its second validation on courses 0-19 (the export's finalists CSV) and its evaluation on
courses 20-119 (`fresh-*.txt`, from `flapai eval FINALIST --episodes 100 --first-course
2000000020 --json`). Run from this folder: python3 choose.py"""
import csv
import json
import re

EXPORTS = {
    "cnn-hour-g-seed20/seed-20": "../cnn-hour-g-seed20/finalists-seed-20.csv",
    "cnn-heldout-seed6/seed-6": "../cnn-heldout-seed6-avx2/finalists-seed-6.csv",
    "cnn-hour-g-seed21/seed-21": "../cnn-hour-g-seed21/finalists-seed-21.csv",
}


def evaluations(path):
    name = None
    for line in open(path):
        if line.startswith("=="):
            name = line.split()[1]
        elif line.startswith("{"):
            yield name, json.loads(line)


for log in ["fresh-g20-seed6.txt", "fresh-g21.txt"]:
    for path, fresh in evaluations(log):
        run = "/".join(path.split("/")[:2])
        episode = int(re.search(r"episode-0*(\d+)", path).group(1))
        rows = {int(r["episode"]): r for r in csv.DictReader(open(EXPORTS[run]))}
        first20 = float(rows[episode]["eval/mean_score"])
        courses_0_99 = (20 * first20 + sum(fresh["scores"][:80])) / 100
        print(
            f"{run:28s} episode {episode:5d}: courses 0-19 {first20:7.2f}, "
            f"20-119 {fresh['mean']:7.2f}, 0-99 {courses_0_99:7.2f}"
        )
