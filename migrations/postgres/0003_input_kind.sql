-- What a job's stored input is: 'mesh' (a surface file) or 'tube' (a JSON tube description).
ALTER TABLE jobs ADD COLUMN input_kind TEXT NOT NULL DEFAULT 'mesh';
