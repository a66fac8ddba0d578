# Shell helpers shared by the scripts that chain jobs with `stirl run` (embedded
# mode) into one data folder. Source it after setting STIRL and DATA_DIR.

# run_job SPEC NAME: runs SPEC to completion with 2 local workers; the summary goes
# to stderr and to $DATA_DIR/NAME.out.
run_job() { "$STIRL" run "$1" --workers 2 --data-dir "$DATA_DIR" | tee "$DATA_DIR/$2.out" >&2; }

# job_id NAME: the id on the summary's first line, "job <id> (<name>) <state> ...".
job_id() { awk '/^job /{print $2; exit}' "$DATA_DIR/$1.out"; }

# dataset_id NAME: the dataset a collect job wrote ("wrote dataset d-…").
dataset_id() {
  local id
  id=$(sed -n 's/.*wrote dataset \(d-[0-9a-f]*\).*/\1/p' "$DATA_DIR/$1.out" | head -n1)
  [ -n "$id" ] || { echo "the $1 job named no dataset (see $DATA_DIR/$1.out)" >&2; return 1; }
  echo "$id"
}
