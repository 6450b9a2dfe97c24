# expect: - <file>
