-- The deployment check's verdict of a succeeded job (api::Verification as JSON), shown in its status.
ALTER TABLE jobs ADD COLUMN verification TEXT;
