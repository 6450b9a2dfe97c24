# expect: 3 <yaml>
phases:
	raise: {}
